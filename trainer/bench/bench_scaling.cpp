// `chimera bench scaling`: the paper's runtime / memory figure. For T = 100, 200, ..., 3200
// (doubling; --lengths), batch 1 (--batch-sizes), inference:
//   student: a rollout of T memory updates from precomputed observation tokens (the CUDA-graph
//            step on CUDA with --graph, else eager) and one query decode at the end;
//            per_step_ms = time / T stays constant, peak memory does not grow with T;
//   teacher: one forward of the transformer over the T observation tokens (what the teacher
//            must recompute at step T) and one query decode; time and memory grow with T.
// Observation encoding is excluded on both sides (the same per-frame cost for both models).
#include <torch/torch.h>

#include "models/student_step_graph.h"
#include "trainer/autocast.h"
#include "trainer/bench/bench_util.h"
#include "trainer/model_factory.h"

namespace chimera::bench {

void bench_scaling(const BenchArgs& args, Report& report) {
  const auto device = bench_device(args);
  const bool bf16 = uses_bf16(args, device);
  const auto f = torch::TensorOptions().device(device);
  const auto batches = or_default(args.batch_sizes, {1});
  const auto lengths = or_default(args.lengths, {100, 200, 400, 800, 1600, 3200});
  torch::NoGradGuard no_grad;
  {
    torch::manual_seed(0);
    auto student = make_student(args.config, /*load_weights=*/false);
    student->to(device);
    student->eval();
    const auto& o = student->options;
    const int64_t side = o.obs.vit.image_size;
    models::StudentRollout rollout(student, device, bf16, args.graph, args.bf16_weights);
    for (int64_t b : batches) {
      const auto goals = torch::randn({b, 1, 3, side, side}, f);
      for (int64_t t : lengths) {
        const auto obs = torch::randn({b, t, o.memory.obs_dim}, f);
        reset_peak_memory(device);
        const auto samples = time_ms(args, device, [&] {
          const auto memory = rollout.final_memory(obs, student->init_memory(b));
          trainer::AutocastGuard autocast(device, bf16);
          student->decode(memory, goals);
        });
        const double med = median(samples);
        add_record(report, "scaling", args, device)
            .set("model", std::string("student"))
            .set("graphed", int64_t{args.graph && device.is_cuda()})
            .set("weights", std::string(bf16 && args.bf16_weights ? "bf16" : "float32"))
            .set("batch", b)
            .set("T", t)
            .set("median_ms", med)
            .set("per_step_ms", med / static_cast<double>(t))
            .set("peak_mem_bytes", peak_memory_bytes(device));
      }
    }
  }
  {
    torch::manual_seed(0);
    auto teacher = make_teacher(args.config, /*load_weights=*/false);
    teacher->to(device);
    teacher->eval();
    const auto& o = teacher->options;
    const int64_t side = o.obs.vit.image_size;
    for (int64_t b : batches) {
      const auto goals = torch::randn({b, 1, 3, side, side}, f);
      for (int64_t t : lengths) {
        const auto obs = torch::randn({b, t, o.transformer.obs_dim}, f);
        reset_peak_memory(device);
        const auto samples = time_ms(args, device, [&] {
          trainer::AutocastGuard autocast(device, bf16);
          teacher->decode(teacher->memory(obs), goals);
        });
        const double med = median(samples);
        const int64_t tokens = t + (o.transformer.bottleneck ? o.transformer.tokens : 0);
        add_record(report, "scaling", args, device)
            .set("model", std::string("teacher"))
            .set("graphed", int64_t{0})
            .set("batch", b)
            .set("T", t)
            .set("median_ms", med)
            .set("per_step_ms", med)
            .set("sdpa_kernel", sdpa_kernel_for(device, bf16, b, o.transformer.heads, tokens,
                                                o.transformer.dim / o.transformer.heads))
            .set("peak_mem_bytes", peak_memory_bytes(device));
      }
    }
  }
}

}  // namespace chimera::bench
