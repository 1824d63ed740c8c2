#pragma once
// Which prefixes of an episode the student is distilled at (DESIGN.md §5), as
// one deterministic rule shared by the distiller and the teacher-target cache
// builder (and recorded in the cache manifest):
//
//   segment length L is a multiple of `stride` in [ceil(min_len / N), max_len / N],
//   the sequence length is T = N * L, and the segment ends are e_n = n * L.
//
// So every end the distiller can ask for is a multiple of `stride` no larger
// than max_len, and the cache stores exactly those (ends_for_length).
#include <cstdint>
#include <random>
#include <string>
#include <vector>

namespace chimera::trainer {

struct SegmentDraw {
  int64_t length = 0;         // T
  std::vector<int64_t> ends;  // e_1 < ... < e_N = T (steps are 1-based counts of frames)
};

class SegmentPlan {
 public:
  SegmentPlan(int64_t min_len, int64_t max_len, int64_t segments, int64_t stride);

  // The segment lengths L that can be drawn, ascending.
  const std::vector<int64_t>& segment_lengths() const { return lengths_; }
  // A draw for one batch; `random` is a uniform 64-bit value (e.g. from the step's seed).
  SegmentDraw draw(uint64_t random) const;
  // The draw with segment length L.
  SegmentDraw with_segment_length(int64_t segment_length) const;
  // Every end the distiller can ask for in an episode of `episode_length` frames:
  // the multiples of stride up to min(episode_length, max_len) that are a segment end
  // of some draw.
  std::vector<int64_t> ends_for_length(int64_t episode_length) const;

  int64_t min_len() const { return min_len_; }
  int64_t max_len() const { return max_len_; }
  int64_t segments() const { return segments_; }
  int64_t stride() const { return stride_; }
  // A one-line description stored in manifests and compared on load.
  std::string describe() const;

 private:
  int64_t min_len_, max_len_, segments_, stride_;
  std::vector<int64_t> lengths_;
};

}  // namespace chimera::trainer
