// `chimera bench cache`: what the teacher-target cache buys.
//   build        the builder's computation on one synthetic episode of distill.max_len frames
//                (frames encoded once, every plan end as a prefix, cache.prefix_batch per forward):
//                targets/s and the teacher's achieved FLOP/s (analytic matmul FLOPs of the
//                prefixes actually run, padding included, see models/model_stats.h)
//   distill-step one distillation step (forward + backward, no optimizer) on a synthetic batch of
//                train.batch_size sequences of the plan's longest T, targets from
//                  cache: a real shard on disk read by the prefetching reader (next batch's
//                         rows requested while the step runs), or
//                  live:  the frozen teacher's forward over the N prefixes, or
//                  none:  λ = 0 (no targets), the floor;
//                with ratio_live_over_cache and the teacher's resident weight bytes (what the
//                cache keeps off the device).
// Times are medians over --repeats after warm-up, synchronized on CUDA.
#include "trainer/bench/bench_cache.h"

#include "trainer/bench/bench_util.h"
#include "trainer/bench/random_steps.h"

#include <torch/torch.h>

#include <cstdlib>
#include <filesystem>
#include <thread>

#include <unistd.h>

#include "checkpoints/durable_file.h"
#include "common/sha256.h"
#include "data/image_norm.h"
#include "data/segment_plan.h"
#include "launch/world.h"
#include "models/model_stats.h"
#include "trainer/cache/cache_manifest.h"
#include "trainer/cache/cached_teacher_targets.h"
#include "trainer/cache/prefix_targets.h"
#include "trainer/cache/shard_writer.h"
#include "trainer/distill_stage.h"
#include "trainer/runtime.h"
#include "trainer/model_factory.h"
#include "trainer/teacher_targets.h"

namespace chimera::bench {
namespace {

namespace fs = std::filesystem;

// A one-shard cache of random targets for episodes 0..B-1 at `ends` (no identity: opened unchecked).
void write_random_cache(const fs::path& dir, int64_t B, const std::vector<int64_t>& ends, int64_t slots, int64_t dim,
                        trainer::cache::TargetDtype dtype, int64_t compression, const data::SegmentPlan& plan) {
  using namespace trainer::cache;
  fs::create_directories(dir);
  TargetRows rows;
  for (int64_t b = 0; b < B; ++b) {
    rows.episodes.push_back(b);
    rows.episodes.push_back(ends.back());
    for (int64_t end : ends) {
      rows.index.push_back(b);
      rows.index.push_back(end);
    }
  }
  rows.targets = encode_targets(torch::randn({rows.rows(), slots, dim}), dtype, "bench");
  const std::string name = shard_file_name(0, 1);
  {
    ShardWriter writer(dir / name, rows.rows(), B, slots, dim, dtype, compression, {}, {});
    writer.append(rows);
    writer.finish();
  }
  CacheManifest m;
  m.identity.teacher_checkpoint = "(random)";
  m.identity.teacher_sha256 = "-";
  m.identity.data_path = "(synthetic)";
  m.identity.data_sha256 = "-";
  m.identity.episodes = B;
  m.identity.plan = PlanRecord::of(plan);
  m.identity.dtype = dtype;
  m.identity.slots = slots;
  m.identity.dim = dim;
  m.compression = compression;
  m.total_targets = rows.rows();
  m.created = utc_now();
  m.chimera_version = CHIMERA_VERSION;
  m.shards.push_back({name, 0, B, rows.rows(), static_cast<int64_t>(fs::file_size(dir / name)),
                      common::Sha256::of_file(dir / name)});
  checkpoints::durable::replace_file(dir / kManifestFile, m.to_yaml());
}

}  // namespace

void bench_cache(const BenchArgs& args, Report& report) {
  const config::Config& config = args.config;
  const torch::Device device = bench_device(args);
  const bool bf16 = uses_bf16(args, device);
  const data::SegmentPlan plan(config.distill.min_len, config.distill.max_len, config.distill.segments,
                                  config.cache.stride);
  const auto draw = plan.for_length(plan.lengths().back());
  const int64_t T = draw.length, S = config.data.image_size;
  const int64_t B = config.train.batch_size;
  const int64_t Q = config.distill.queries > 0 ? config.distill.queries : 16;
  const auto dtype = trainer::cache::parse_dtype(config.cache.dtype);
  torch::manual_seed(0);
  auto teacher_model = make_teacher(config, /*load_weights=*/false);
  const auto teacher_options = teacher_model->options;
  const int64_t teacher_bytes = weight_bytes(*teacher_model, /*bf16=*/false);

  // --- builder: one episode of T frames, all its plan ends --------------------
  {
    teacher_model->to(device);
    teacher_model->eval();
    const auto ends = plan.ends_for_length(T);
    const auto rgb = torch::randint(0, 256, {T, S, S, 3}, torch::kUInt8);  // as read from the episode file
    auto odometry = torch::zeros({T, 7});
    odometry.select(1, 3).fill_(1.0);
    const auto samples = time_ms(args, device, [&] {
      // As trainer/cache/cache_builder.cpp: normalized on the device, then the prefixes.
      trainer::cache::episode_prefix_targets(teacher_model, data::normalize_on_device(rgb, device), odometry, ends,
                                             config.cache.prefix_batch, device, bf16);
    });
    double flops = T * models::observation_encoder_flops(teacher_options.obs);
    for (size_t first = 0; first < ends.size(); first += config.cache.prefix_batch) {
      const size_t last = std::min(ends.size(), first + static_cast<size_t>(config.cache.prefix_batch));
      flops += static_cast<double>(last - first) * models::history_transformer_flops(teacher_options.transformer,
                                                                                      ends[last - 1]);
    }
    const double ms = median(samples);
    add_record(report, "build", args, device)
        .set("episode_frames", T)
        .set("targets_per_episode", static_cast<int64_t>(ends.size()))
        .set("prefix_batch", config.cache.prefix_batch)
        .set("median_ms_per_episode", ms)
        .set("targets_per_s", 1000.0 * static_cast<double>(ends.size()) / ms)
        .set("teacher_gflop_per_episode", flops / 1e9)
        .set("teacher_tflops_per_s", flops / (ms * 1e-3) / 1e12);
  }

  // --- distillation step: cache vs live vs none --------------------------------
  auto comm = launch::World::get().new_communicator(trainer::communicator_options(config.distributed), device);
  torch::manual_seed(1);
  auto student = make_student(config, /*load_weights=*/false);
  student->to(device);
  student->train();
  const data::Batch batch = synthetic_batch(B, T, draw.ends, S, Q);
  const auto tmp = fs::temp_directory_path() / ("chimera-bench-cache-" + std::to_string(::getpid()));
  // Removed however this part ends (an out-of-memory error included).
  struct RemoveOnExit {
    fs::path dir;
    ~RemoveOnExit() {
      std::error_code ec;
      checkpoints::durable::remove_tree(dir, ec);
    }
  } remove_tmp{tmp};
  write_random_cache(tmp, B, draw.ends, config.model.teacher.tokens, config.model.teacher.dim, dtype,
                     config.cache.compression, plan);
  trainer::LiveTeacherTargets live(teacher_model, device, config.train.bf16);
  double ms_cache = 0, ms_live = 0;
  {
    trainer::cache::CachedTeacherTargets cached(tmp);
    const auto rollout = trainer::make_training_rollout(config, student, device);
    for (const std::string mode : {"none", "cache", "live"}) {
      trainer::DistillStepContext ctx{student, &config, device, mode == "none" ? 0.0 : config.distill.weight,
                                      nullptr, comm.get(), rollout};
      if (mode == "cache") cached.prefetch(batch);
      const auto samples = time_ms(args, device, [&] {
        torch::Tensor targets;
        if (mode == "cache") {
          targets = cached.targets(batch, device);
          cached.prefetch(batch);  // the next step's rows, read while this step runs
        } else if (mode == "live") {
          targets = live.targets(batch, device);
        }
        trainer::distill_step(ctx, batch, targets);
        student->zero_grad();
      });
      const double ms = median(samples);
      if (mode == "cache") ms_cache = ms;
      if (mode == "live") ms_live = ms;
      auto& record = add_record(report, "distill-step", args, device)
                         .set("targets", std::string(mode))
                         .set("batch", B)
                         .set("T", T)
                         .set("segments", plan.segments())
                         .set("queries_per_segment", Q)
                         .set("median_ms", ms);
      if (mode == "cache") {
        const auto stats = cached.cache().stats();
        record.set("cache_dtype", dtype_name(dtype))
            .set("cache_bytes_per_step", stats.bytes / std::max<int64_t>(1, stats.hits / (B * plan.segments())))
            .set("prefetch_wait_ms_total", 1000.0 * cached.prefetcher().wait_seconds());
      }
      if (mode == "live") {
        record.set("teacher_weight_bytes", teacher_bytes).set("ratio_live_over_cache", ms_live / ms_cache);
      }
    }
  }
}

}  // namespace chimera::bench
