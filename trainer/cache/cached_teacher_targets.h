#pragma once
// distill.teacher=cache: the targets B̃_{e_n} read from a cache built by
// `chimera build-cache`, through a prefetching reader (the next batch's rows are
// read on a background thread while the current step runs).
//
// Opening refuses (CacheError, exit 2, naming what differs) a cache built from
// another teacher checkpoint (sha256 of its weights), another data set (data
// sha256, episode count), with another target shape, or whose segment plan does
// not hold every end the distiller's plan can ask for (a cache built for stride
// s also serves plans whose ends are all on its grid, e.g. other N or bptt).
// A (episode, end) missing at run time is a CacheError too, never a substitute.
#include <memory>
#include <string>

#include "data/episode_dataset.h"
#include "trainer/cache/target_cache.h"
#include "trainer/cache/target_prefetcher.h"
#include "trainer/config/config.h"
#include "trainer/teacher_targets.h"

namespace chimera::monitoring {
class TrainingMetrics;
}

namespace chimera::trainer::cache {

class CachedTeacherTargets : public TeacherTargets {
 public:
  // The cache folder: distill.cache, else cache.out. `verbose`: print what was opened.
  CachedTeacherTargets(const config::Config& config, data::EpisodeDataset& dataset, bool verbose);
  // Opens `dir` without any identity check (benchmarks, tests).
  explicit CachedTeacherTargets(const std::filesystem::path& dir);

  torch::Tensor targets(const data::Batch& batch, const torch::Device& device) override;
  void prefetch(const data::Batch& next) override;
  std::string summary() const override;

  // chimera_cache_targets_total{result=hit|miss} go there (may be null).
  void set_metrics(monitoring::TrainingMetrics* metrics) { metrics_ = metrics; }
  TargetCache& cache() { return *cache_; }
  const TargetPrefetcher& prefetcher() const { return *prefetcher_; }

 private:
  std::unique_ptr<TargetCache> cache_;
  std::unique_ptr<TargetPrefetcher> prefetcher_;
  monitoring::TrainingMetrics* metrics_ = nullptr;
};

// Which folder distillation reads: distill.cache, else cache.out.
std::string cache_dir_of(const config::Config& config);

}  // namespace chimera::trainer::cache
