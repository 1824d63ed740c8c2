// `chimera bench student-step`: latency of one recurrent inference step of the student at
// batch 1 and 32 (--batch-sizes): encode one frame (image + odometry), update the memory, decode
// one query image from it — what an agent pays per time step. Variants:
//   eager               the model's calls one by one under bf16 autocast (fp32 master weights),
//                       what bench/reference does in PyTorch eager;
//   graph               the same step replayed as one CUDA graph (models/student_step_graph.h);
//   graph-bf16-weights  the graph with the weights stored in bf16 (no per-step weight casts:
//                       the step then reads each weight once, as the bandwidth limit assumes).
// Beside each: the weight-bandwidth limit = weight bytes / --bandwidth (bf16 weights: 2 bytes
// per parameter), the floor for batch 1 where every weight is read once per step.
#include <torch/torch.h>

#include "models/model_stats.h"
#include "models/student_step_graph.h"
#include "trainer/autocast.h"
#include "trainer/bench/bench_util.h"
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
    bool bf16_weights;
  };
  std::vector<Variant> variants = {{"eager", false, false}};
  if (args.graph) variants.push_back({"graph", true, false});
  if (args.graph && device.is_cuda() && bf16) variants.push_back({"graph-bf16-weights", true, true});

  for (const auto& variant : variants) {
    if (variant.bf16_weights) student->to(torch::kBFloat16);  // last variant: the fp32 copy is not needed again
    const auto wdtype = variant.bf16_weights ? torch::kBFloat16 : torch::kFloat32;
    const int64_t wbytes = weight_bytes(*student, bf16);
    for (int64_t b : or_default(args.batch_sizes, {1, 32})) {
      const auto f = torch::TensorOptions().device(device).dtype(wdtype);
      const auto image = torch::randn({b, 3, side, side}, f), odometry = torch::randn({b, o.obs.odom_in}, f);
      const auto goals = torch::randn({b, 1, 3, side, side}, f);
      reset_peak_memory(device);
      std::vector<double> samples;
      bool graphed = false;
      if (!variant.graph) {
        torch::NoGradGuard no_grad;
        torch::Tensor memory = student->init_memory(b);
        samples = time_ms(args, device, [&] {
          trainer::AutocastGuard autocast(device, bf16);
          const auto obs = student->obs_encoder_->forward(image, odometry);
          memory = student->update(memory, obs);
          student->decode(memory, goals);
        });
      } else {
        models::StudentStepGraphOptions so;
        so.batch = b;
        so.encode_frame = true;
        so.queries = 1;
        so.bf16 = bf16 && !variant.bf16_weights;
        models::StudentStepGraph step(student, so, device);
        graphed = step.graphed();
        step.reset(student->init_memory(b));
        samples = time_ms(args, device, [&] { step.step(image, odometry, goals); });
      }
      const double med = median(samples);
      add_record(report, "student-step", args, device)
          .set("variant", variant.name)
          .set("graphed", int64_t{graphed})
          .set("weights", std::string(variant.bf16_weights ? "bf16" : "float32"))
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
          .set("peak_mem_bytes", peak_memory_bytes(device));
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
