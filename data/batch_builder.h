#pragma once
// Assembles one Batch from a list of episodes (synchronously; BatchLoader runs
// it on background threads).
//
// Sequence: T drawn by the segment plan (data/segment_plan.h: T ~ U over the multiples of
// `stride` in [min_len, max_len]; stride 1 = any integer), clamped to the shortest episode of
// the batch; each sample's window start ~ U[0, length − T] (0 if !random_window).
// Length curriculum (length_ramp_batches = R > 0): batch k draws T <= m_k, short
// sequences first: m_k = min_len for the first H = length_hold_batches batches, then
// m_k = min_len + ceil((max_len − min_len)·min(1, (k + 1 − H)/R)).
// Query steps: the plan's segment ends minus one, e_n − 1 (N = `segments`; N = 1: the end of
// the sequence, the teacher's case); Batch::segment_ends holds the e_n.
// Queries at step s, for a window starting at episode step w:
//   observed: window frames 0..s, `observed_queries` of them drawn without
//             replacement (−1 = all s+1);
//   alternative: views seen within the window by step s — first_seen in [w, w+s],
//             or first_seen < w and some window position 0..s within alt_radius_m
//             (xz) of the view — `alt_queries` of them (−1 = as many as observed
//             queries). Fewer eligible than asked: padded, valid = false.
// Q = observed_queries + alt_queries when both are fixed (stable shapes), else the
// batch maximum. Ground truth: models::relative_pose(pose[s], query pose).
// Randomness comes only from `seed`: the same (episodes, seed) give the same batch.
// T comes from `seed` alone and each sample's window and queries from
// (seed, episode), so a global batch split over ranks (same seed on every rank)
// is drawn exactly as one rank would draw it.
#include <cstdint>
#include <memory>
#include <vector>

#include "data/batch.h"
#include "data/episode_dataset.h"
#include "data/segment_plan.h"

namespace chimera::data {

struct BatchOptions {
  int64_t min_len = 50, max_len = 200;
  int64_t length_ramp_batches = 0;  // > 0: the curriculum above
  int64_t length_hold_batches = 0;  // the curriculum's batches at T = min_len before its ramp
  int64_t segments = 1;
  int64_t stride = 1;  // T and every segment end on this grid (the teacher-target cache's cache.stride)
  int64_t observed_queries = -1;
  int64_t alt_queries = -1;
  bool random_window = true;
  // Allocate the image tensors (rgb, query images) in page-locked memory and read the frames
  // straight into them: no stacking copy, no pinning copy (BatchLoader sets it with pin_memory;
  // needs CUDA).
  bool pinned = false;
};

class BatchBuilder {
 public:
  BatchBuilder(std::shared_ptr<EpisodeDataset> dataset, BatchOptions options);
  // batch_index: the batch's place in the run (global step), for the length curriculum.
  Batch build(const std::vector<int64_t>& episodes, uint64_t seed, int64_t batch_index = 0) const;
  // The longest T batch `batch_index` may draw (max_len without a curriculum).
  int64_t longest_at(int64_t batch_index) const;
  const BatchOptions& options() const { return options_; }
  const SegmentPlan& plan() const { return plan_; }

 private:
  std::shared_ptr<EpisodeDataset> dataset_;
  BatchOptions options_;
  SegmentPlan plan_;
};

}  // namespace chimera::data
