#pragma once
// Where a student sequence is cut into segments (DESIGN.md §5): one rule shared by the batch
// builder (which query steps a batch has), the distiller, the teacher-target cache builder
// (which ends it stores, recorded in its manifest) and the config's validation.
//
//   T is drawn uniformly from the lengths in [min_len, max_len] that are multiples of `stride`
//   (stride 1: any integer, the paper's T ~ U[50, 200]);
//   the N segments are as equal as the stride allows: with T = stride * k,
//   e_n = stride * ceil(n * k / N), n = 1..N, so e_N = T and segment lengths differ by at most
//   one stride.
//
// A larger stride puts every end on a coarser grid: fewer ends for the cache to store (about
// 1 / stride of them), at the cost of drawing T from multiples of the stride only.
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

namespace chimera::data {

class Rng;

struct SegmentDraw {
  int64_t length = 0;         // T
  std::vector<int64_t> ends;  // e_1 < ... < e_N = T (1-based counts of frames)
};

class SegmentPlan {
 public:
  // Throws std::invalid_argument, naming the settings, when they are not valid or no T fits.
  SegmentPlan(int64_t min_len, int64_t max_len, int64_t segments, int64_t stride = 1);
  // Whether the settings are ones the plan can judge: 0 < min_len <= max_len, segments > 0, stride > 0.
  static bool valid_settings(int64_t min_len, int64_t max_len, int64_t segments, int64_t stride);
  // Whether valid settings leave a T: a multiple of the stride in [min_len, max_len] with at
  // least one stride per segment.
  static bool fits(int64_t min_len, int64_t max_len, int64_t segments, int64_t stride);

  // The sequence lengths T that can be drawn, ascending.
  const std::vector<int64_t>& lengths() const { return lengths_; }
  // A batch's draw, one uniform_int from `rng`: T uniform over the lengths up to `longest` (the
  // length curriculum's cap; the shortest length when none is that short), then clamped to the
  // `available` frames of the batch's shortest episode.
  SegmentDraw draw(Rng& rng, int64_t longest = std::numeric_limits<int64_t>::max(),
                   int64_t available = std::numeric_limits<int64_t>::max()) const;
  // The segment ends of a sequence of T frames (T >= segments; T need not be drawable: a
  // sequence clamped to a short episode keeps the same rule).
  SegmentDraw for_length(int64_t T) const;
  // Every end a draw of at most min(episode_length, max_len) frames can ask for, ascending:
  // what the cache stores for an episode of that length.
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

}  // namespace chimera::data
