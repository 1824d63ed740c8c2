// `chimera bench student-step`: latency of one recurrent inference step of the student at
// batch 1 and 32 (--batch-sizes): encode one frame (image + odometry), update the memory, decode
// one query image from it — what an agent pays per time step. Variants:
//   eager   the model's calls one by one under bf16 autocast (fp32 master weights), what
//           bench/reference does in PyTorch eager;
//   graph   the step replayed as one CUDA graph (models/student_step_graph.h), by default (CUDA
//           with bf16) on a bf16 copy of the weights without autocast, the Kinaema gate's hidden
//           products fused: no per-step weight casts, the step reads each weight once, as the
//           bandwidth limit assumes. --fp32-weights: on the fp32 master weights under autocast;
//   graph-overlap  (CUDA) as graph, the goal images encoded on a second stream beside the frame
//           encoding and the update (StudentStepGraphOptions::overlap_goals).
// Beside each: the weight-bandwidth limit = weight bytes / --bandwidth (bf16: 2 bytes per
// parameter), the floor for batch 1 where every weight is read once per step; and the ATen ops
// one step calls on the host (eager: about the kernels it launches).
#include <functional>
#include <memory>

#include <torch/torch.h>

#include "models/model_stats.h"
#include "models/student_step_graph.h"
#include "trainer/autocast.h"
#include "trainer/bench/bench_util.h"
#include "trainer/bench/op_counter.h"
#include "trainer/bench/step_profiler.h"
#include "trainer/model_factory.h"

namespace chimera::bench {

namespace {

void measure(const BenchArgs& args, const torch::Device& device, Report& report) {
  const bool bf16 = uses_bf16(args, device);
  torch::manual_seed(0);
  auto student = make_student(args.config, /*load_weights=*/false);
  student->to(device);
  student->eval();
  const auto& o = student->options;
  const int64_t side = o.obs.vit.image_size, params = models::count_parameters(*student);
  const double step_flops = models::observation_encoder_flops(o.obs) + models::kinaema_update_flops(o.memory) +
                            models::pose_decoder_flops(o.decoder, o.memory.slots, 1);
  const std::string kinaema_kernel =
      sdpa_kernel_for(device, bf16, 1, o.memory.heads, o.memory.slots, o.memory.dim / o.memory.heads);
  const std::string vit_kernel = sdpa_kernel_for(device, bf16, 1, o.obs.vit.heads, 1 + o.obs.vit.num_patches(),
                                                 o.obs.vit.embed_dim / o.obs.vit.heads);

  struct Variant {
    std::string name;
    bool graph;
    bool overlap_goals;
  };
  std::vector<Variant> variants = {{"eager", false, false}};
  if (args.graph) variants.push_back({"graph", true, false});
  // The goals encoded on a second stream, a parallel branch of the graph (CUDA only).
  if (args.graph && device.is_cuda()) variants.push_back({"graph-overlap", true, true});
  const int64_t wbytes = weight_bytes(*student, bf16);

  for (const auto& variant : variants) {
    // The graph's weights: a bf16 copy by default (see StudentStepGraphOptions::bf16_weights).
    const bool bf16_weights = variant.graph && bf16 && args.bf16_weights;
    std::string weights = bf16_weights ? "bf16" : "float32";
    for (int64_t b : or_default(args.batch_sizes, {1, 32})) {
      const auto f = torch::TensorOptions().device(device).dtype(torch::kFloat32);
      const auto image = torch::randn({b, 3, side, side}, f), odometry = torch::randn({b, o.obs.odom_in}, f);
      const auto goals = torch::randn({b, 1, 3, side, side}, f);
      reset_peak_memory(device);
      // One step as a closure, timed and (--profile) profiled the same way in both variants.
      std::function<void()> step_fn;
      bool graphed = false;
      torch::Tensor memory;
      std::unique_ptr<models::StudentStepGraph> graph;
      torch::Tensor image_w, odometry_w, goals_w;
      if (!variant.graph) {
        memory = student->init_memory(b);
        step_fn = [&] {
          torch::NoGradGuard no_grad;
          trainer::AutocastGuard autocast(device, bf16);
          const auto obs = student->obs_encoder_->forward(image, odometry);
          memory = student->update(memory, obs);
          student->decode(memory, goals);
        };
      } else {
        models::StudentStepGraphOptions so;
        so.batch = b;
        so.encode_frame = true;
        so.queries = 1;
        so.bf16 = bf16;
        so.bf16_weights = args.bf16_weights;
        so.overlap_goals = variant.overlap_goals;
        graph = std::make_unique<models::StudentStepGraph>(student, so, device);
        graphed = graph->graphed();
        // Inputs in the step's own dtype, so timing excludes the fp32 -> bf16 input casts.
        const auto wdtype = graph->runner()->parameters().front().scalar_type();
        image_w = image.to(wdtype), odometry_w = odometry.to(wdtype), goals_w = goals.to(wdtype);
        graph->reset(student->init_memory(b));
        step_fn = [&] { graph->step(image_w, odometry_w, goals_w); };
      }
      step_fn();  // settles lazy state (a graph's capture) before the ops of one step are counted
      OpCounts ops;
      {
        OpCounter counter;
        step_fn();
        ops = counter.counts();
      }
      const std::vector<double> samples = time_ms(args, device, step_fn);
      const double med = median(samples);
      add_record(report, "student-step", args, device)
          .set("variant", variant.name)
          .set("graphed", int64_t{graphed})
          .set("weights", weights)
          .set("batch", b)
          .set("queries_per_step", int64_t{1})
          .set("image_size", side)
          .set("slots", o.memory.slots)
          .set("memory_dim", o.memory.dim)
          .set("params", params)
          .set("weight_bytes", wbytes)
          .set("median_ms", med)
          .set("min_ms", *std::min_element(samples.begin(), samples.end()))
          .set("steps_per_s", med > 0 ? 1e3 / med : 0.0)
          .set("bandwidth_Bps", args.bandwidth)
          .set("hbm_limit_ms", 1e3 * static_cast<double>(wbytes) / args.bandwidth)
          .set("flops_per_step", step_flops * static_cast<double>(b))
          .set("tflops", med > 0 ? step_flops * static_cast<double>(b) / (med * 1e-3) / 1e12 : 0.0)
          .set("sdpa_kernel_memory", kinaema_kernel)
          .set("sdpa_kernel_vit", vit_kernel)
          .set("peak_mem_bytes", peak_memory_bytes(device))
          // Host-side ops of one step: eager, ~ the kernels it launches; a replayed graph, its few copies.
          .set("aten_leaf_ops_per_step", ops.leaf)
          .set("aten_kernel_ops_per_step", ops.kernels)
          .set("kernel_ops", ops.kernel_summary(8));
      if (!args.profile.empty()) {
        profile_step(args.profile, "student-step-" + variant.name + "-b" + std::to_string(b), device, step_fn,
                     report.records().back());
      }
    }
  }
}

}  // namespace

void bench_student_step(const BenchArgs& args, Report& report) {
  const auto device = bench_device(args);
  measure(args, device, report);  // the model is freed before the reference runs
  if (args.reference) run_reference("student-step", args, device, report);
}

}  // namespace chimera::bench
