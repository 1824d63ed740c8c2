#include "trainer/cache/cached_teacher_targets.h"

#include <torch/torch.h>

#include <algorithm>
#include <cstdio>
#include <iostream>

#include "monitoring/training_metrics.h"
#include "trainer/cache/cache_error.h"
#include "trainer/cache/cache_inputs.h"
#include "trainer/cache/cache_verify.h"
#include "trainer/run_setup.h"

namespace chimera::trainer::cache {

std::string cache_dir_of(const config::Config& config) {
  return config.distill.cache.empty() ? config.cache.out : config.distill.cache;
}

CachedTeacherTargets::CachedTeacherTargets(const std::filesystem::path& dir)
    : cache_(std::make_unique<TargetCache>(dir)), prefetcher_(std::make_unique<TargetPrefetcher>(*cache_)) {}

CachedTeacherTargets::CachedTeacherTargets(const config::Config& config, data::EpisodeDataset& dataset, bool verbose) {
  const std::filesystem::path dir = cache_dir_of(config);
  const CacheManifest manifest = CacheManifest::read(dir);  // "not a cache" before anything else
  require_verified_cache(dir);  // a damaged shard is refused before it trains anything
  const TeacherIdentity teacher = teacher_identity(config.distill.teacher_checkpoint);
  const CacheIdentity wanted = wanted_identity(config, dataset, teacher);
  const auto diffs = identity_differences(manifest.identity, wanted, /*plan=*/false, /*dtype=*/false);
  if (!diffs.empty()) {
    std::string all;
    for (const auto& d : diffs) all += (all.empty() ? "" : "; ") + d;
    throw CacheError(dir.string() + ": refused: " + all);
  }
  cache_ = std::make_unique<TargetCache>(dir);
  // Every end the distiller's plan can ask for must be cached.
  const data::SegmentPlan plan = wanted.plan.plan();
  for (int64_t episode = 0; episode < wanted.episodes; ++episode) {
    for (int64_t end : plan.ends_for_length(dataset.episode_length(episode))) {
      if (!cache_->find(episode, end)) {
        throw CacheError(dir.string() + ": refused: segment plan: the cache was built for " +
                         manifest.identity.plan.describe() + "; distill's " + plan.describe() + " needs episode " +
                         std::to_string(episode) + " at end " + std::to_string(end) + ", which is not cached");
      }
    }
  }
  // Pinned reads for a GPU distiller: the (N, B, S, E) targets then copy asynchronously.
  prefetcher_ = std::make_unique<TargetPrefetcher>(*cache_, pin_host_memory(config));
  if (verbose) {
    std::cout << "[distill] teacher targets from the cache " << dir.string() << " (" << manifest.total_targets
              << " targets, " << dtype_name(manifest.identity.dtype) << ", " << manifest.identity.plan.describe()
              << (manifest.identity.plan == wanted.plan ? "" : "; serves distill's " + plan.describe()) << ")\n";
  }
}

void CachedTeacherTargets::prefetch(const data::Batch& next) { prefetcher_->request(next.episodes, next.segment_ends); }

torch::Tensor CachedTeacherTargets::targets(const data::Batch& batch, const torch::Device& device) {
  torch::Tensor out;
  try {
    out = prefetcher_->take(batch.episodes, batch.segment_ends);
  } catch (const CacheError&) {
    if (metrics_) metrics_->on_cache_lookup(0, 1);
    throw;
  }
  if (metrics_) metrics_->on_cache_lookup(out.size(0) * out.size(1), 0);
  return out.to(device, /*non_blocking=*/true);
}

std::string CachedTeacherTargets::summary() const {
  const auto s = cache_->stats();
  char line[320];
  std::snprintf(line, sizeof(line),
                "cache: %lld targets read (hits %lld, misses %lld), %.3g MB in %.3g s (%.4g targets/s of read time), "
                "%lld batches prefetched, %.3g s waited for them",
                static_cast<long long>(s.hits), static_cast<long long>(s.hits), static_cast<long long>(s.misses),
                s.bytes / 1e6, s.read_seconds, s.hits / std::max(s.read_seconds, 1e-9),
                static_cast<long long>(prefetcher_->prefetched()), prefetcher_->wait_seconds());
  return line;
}

}  // namespace chimera::trainer::cache
