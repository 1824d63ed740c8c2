#pragma once
// `chimera build-cache`: runs the frozen teacher once over the training split and
// stores B̃_e for every (episode, end) the segment plan can ask for
// (SegmentPlan::ends_for_length), data-parallel over the ranks: rank r takes
// episodes r, r+W, r+2W, … and writes its own shard. See trainer/cache/FORMAT.md
// for the layout and the commit / resume protocol.
#include "trainer/config/config.h"

namespace chimera::trainer::cache {

struct BuildSummary {
  int64_t targets_total = 0;     // this rank
  int64_t targets_computed = 0;  // this run, this rank (the rest were committed before)
  double seconds = 0;            // of the computing part
  double targets_per_s = 0;
  bool already_complete = false;
};

// Returns the process exit code (0, or 75 when stopped by a signal after a commit).
int run_build_cache(const config::Config& config, BuildSummary* summary = nullptr);

}  // namespace chimera::trainer::cache
