// `chimera bench teacher-train`: throughput of one teacher training step (forward + backward,
// L_RPE + L_MIM, no optimizer step) at batch 32 (--batch-sizes; default train.batch_size) and
// T in {100, 200, 400} (--lengths), with train.queries (--queries) query images per sequence, on
// random inputs of the configured sizes. Reports sequences/s, tokens/s (frames/s) and MFU, and
// the ATen ops of one more step, untimed, with the session's optimizer part added (CountedStep,
// bench_util.h: forward, backward, grad sync + clip, AdamW).
//
// FLOPs (models/model_stats.h counts the matrix products of one forward, multiply-add = 2):
//   per sequence: T * observation_encoder + history_transformer(T) + pose_decoder(S tokens, Q)
//                 + Q * vit (the goal encoder again, with the MIM mask) + mim_head(P, S, Q),
//   training = 3 x forward (backward = 2 x forward: input and weight gradients).
// MFU = training FLOPs / time / --peak-flops (default 989e12, H100 SXM dense bf16).
// Activation checkpointing: train.activation_checkpointing (--activation-checkpointing), reported
// with train.recompute_chunk in every record; FLOPs count the model, not the recompute (so MFU
// drops by the recomputed share).
#include <torch/torch.h>

#include "models/model_stats.h"
#include "models/train_flops.h"
#include "trainer/bench/bench_util.h"
#include "trainer/bench/random_steps.h"
#include "trainer/bench/step_profiler.h"
#include "trainer/model_factory.h"

namespace chimera::bench {

namespace {

void measure(const BenchArgs& args, const torch::Device& device, Report& report) {
  const bool bf16 = uses_bf16(args, device);
  torch::manual_seed(0);
  auto teacher = make_teacher(args.config, /*load_weights=*/false);
  teacher->to(device);
  teacher->train();
  const auto& o = teacher->options;
  const int64_t side = o.obs.vit.image_size, q = args.queries;
  for (int64_t b : or_default(args.batch_sizes, {args.config.train.batch_size})) {
    for (int64_t t : or_default(args.lengths, {100, 200, 400})) {
      const auto forward = random_teacher_loss(teacher, device, bf16, b, t, q);
      auto step = [&] {
        teacher->zero_grad(/*set_to_none=*/true);
        forward().backward();
      };
      reset_peak_memory(device);
      const auto samples = time_ms(args, device, step);
      const double flops = models::teacher_train_flops(o, t, q) * static_cast<double>(b);
      const int64_t tokens = t + (o.transformer.bottleneck ? o.transformer.tokens : 0);
      auto& record = add_record(report, "teacher-train", args, device)
                         .set("batch", b)
                         .set("T", t)
                         .set("queries", q)
                         .set("image_size", side)
                         .set("dim", o.transformer.dim)
                         .set("layers", o.transformer.layers)
                         .set("params", models::count_parameters(*teacher))
                         .set("activation_checkpointing", args.config.train.activation_checkpointing)
                         .set("recompute_chunk", args.config.train.recompute_chunk);
      const double sec = 1e-3 * set_step_throughput(record, samples, b, flops, args);
      record.set("tokens_per_s", sec > 0 ? static_cast<double>(b * t) / sec : 0.0)
          .set("sdpa_kernel_transformer", sdpa_kernel_for(device, bf16, b, o.transformer.heads, tokens,
                                                          o.transformer.dim / o.transformer.heads))
          .set("sdpa_kernel_vit", sdpa_kernel_for(device, bf16, 1, o.obs.vit.heads, 1 + o.obs.vit.num_patches(),
                                                  o.obs.vit.embed_dim / o.obs.vit.heads))
          .set("peak_mem_bytes", peak_memory_bytes(device));
      if (!args.profile.empty()) {
        profile_step(args.profile, "teacher-train-b" + std::to_string(b) + "-T" + std::to_string(t), device, step,
                     record);
      }
      CountedStep counted(*teacher, args.config, device);
      const auto loss = forward();
      counted.mark("forward");
      loss.backward();
      counted.mark("backward");
      counted.finish(record);
    }
  }
}

}  // namespace

void bench_teacher_train(const BenchArgs& args, Report& report) {
  const auto device = bench_device(args);
  measure(args, device, report);
  if (args.reference) run_reference("teacher-train", args, device, report);
}

}  // namespace chimera::bench
