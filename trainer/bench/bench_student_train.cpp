// `chimera bench student-train`: one distillation step of the student, through the very
// function `chimera distill` runs (trainer::distill_step, trainer/distill_stage.h): a sequence
// of T frames (--lengths, default 200: the paper's longest T) in N = distill.segments segments
// as `chimera distill` cuts it (data/segment_plan.h), batch --batch-sizes
// (default train.batch_size = 32), --queries query images per segment end (default 16; 0: the
// paper's density, every frame up to the end and as many alternative views, as distill.queries 0),
// λ = distill.weight; the bottleneck targets B̃ are precomputed, as the teacher-target cache
// supplies them (random tensors of the right shape: this is about time). The synthetic batch is
// already on the device (host->device copies are excluded, as in bench/reference; the loader's
// are pinned and asynchronous). Forward + backward of the whole rollout, memory detached every
// distill.bptt steps (0 = at each segment end), each piece back-propagated when complete; no
// optimizer step (timed); the ATen ops of one more step, untimed, are counted with the session's
// optimizer part added (CountedStep, bench_util.h).
//
// FLOPs per sequence: T * (observation_encoder + kinaema_update) + N * (readout + the decoder's memory
// projection) + every end's queries * pose_decoder_query (models/train_flops.h),
// training = 3 x forward. MFU against --peak-flops.
// Activation checkpointing: train.activation_checkpointing (--activation-checkpointing), reported
// with train.recompute_chunk in every record; FLOPs count the model, not the recompute.
#include <torch/torch.h>

#include "data/segment_plan.h"
#include "models/model_stats.h"
#include "models/train_flops.h"
#include "trainer/bench/bench_util.h"
#include "trainer/bench/random_steps.h"
#include "trainer/bench/step_profiler.h"
#include "trainer/distill_stage.h"
#include "trainer/model_factory.h"

namespace chimera::bench {
namespace {

void measure(const BenchArgs& args, const torch::Device& device, Report& report) {
  torch::manual_seed(0);
  auto student = make_student(args.config, /*load_weights=*/false);
  student->to(device);
  student->train();
  const bool bf16 = uses_bf16(args, device);
  const auto& o = student->options;
  const int64_t side = o.obs.vit.image_size, q = args.queries, n = args.config.distill.segments;
  const int64_t bptt = args.config.distill.bptt;
  for (int64_t b : or_default(args.batch_sizes, {args.config.train.batch_size})) {
    for (int64_t t : or_default(args.lengths, {200})) {
      const int64_t total = t;
      const auto run_step = random_student_step(student, args.config, device, b, t, q);
      torch::Tensor loss;
      auto step = [&] {
        student->zero_grad(/*set_to_none=*/true);
        loss = run_step(/*reducer=*/nullptr);
      };
      reset_peak_memory(device);
      const auto samples = time_ms(args, device, step);
      const int64_t queries = student_step_queries(data::SegmentPlan(t, t, n).for_length(t).ends, q);
      const double flops = models::student_train_flops(o, total, n, queries) * static_cast<double>(b);
      auto& record = add_record(report, "student-train", args, device)
                         .set("batch", b)
                         .set("T", t)
                         .set("segments", n)
                         .set("steps", total)
                         .set("queries_per_segment", q)
                         .set("queries_per_sequence", queries)
                         .set("bptt", bptt)
                         .set("image_size", side)
                         .set("params", models::count_parameters(*student))
                         .set("activation_checkpointing", args.config.train.activation_checkpointing)
                         .set("recompute_chunk", args.config.train.recompute_chunk)
                         .set("graph_rollout", trainer::graph_rollout_enabled(args.config, device));
      const double sec = 1e-3 * set_step_throughput(record, samples, b, flops, args);
      record.set("frames_per_s", sec > 0 ? static_cast<double>(b * total) / sec : 0.0)
          .set("sdpa_kernel_memory",
               sdpa_kernel_for(device, bf16, b, o.memory.heads, o.memory.slots, o.memory.dim / o.memory.heads))
          .set("peak_mem_bytes", peak_memory_bytes(device))
          .set("loss", loss.item<double>());
      if (!args.profile.empty()) {
        profile_step(args.profile, "student-train-b" + std::to_string(b) + "-T" + std::to_string(t), device, step,
                     record);
      }
      // distill_step interleaves forward and backward (one backward per detached piece): one phase.
      CountedStep counted(*student, args.config, device);
      run_step(&counted.reducer());  // the earlier pieces' backward under no_sync, as in distill
      counted.mark("forward_backward");
      counted.finish(record);
    }
  }
}

}  // namespace

void bench_student_train(const BenchArgs& args, Report& report) {
  const auto device = bench_device(args);
  measure(args, device, report);
  if (args.reference) run_reference("student-train", args, device, report);
}

}  // namespace chimera::bench
