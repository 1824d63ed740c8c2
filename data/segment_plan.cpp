#include "data/segment_plan.h"

#include <algorithm>
#include <set>
#include <stdexcept>

#include "data/rng.h"

namespace chimera::data {
namespace {

// The shortest T on the stride grid: it must hold one stride per segment, or two ends would coincide.
int64_t shortest(int64_t min_len, int64_t segments, int64_t stride) {
  return std::max((min_len + stride - 1) / stride, segments) * stride;
}

}  // namespace

bool SegmentPlan::valid_settings(int64_t min_len, int64_t max_len, int64_t segments, int64_t stride) {
  return segments > 0 && stride > 0 && min_len > 0 && max_len >= min_len;
}

bool SegmentPlan::fits(int64_t min_len, int64_t max_len, int64_t segments, int64_t stride) {
  return shortest(min_len, segments, stride) <= max_len;
}

SegmentPlan::SegmentPlan(int64_t min_len, int64_t max_len, int64_t segments, int64_t stride)
    : min_len_(min_len), max_len_(max_len), segments_(segments), stride_(stride) {
  if (!valid_settings(min_len, max_len, segments, stride)) {
    throw std::invalid_argument("segment plan: need 0 < min_len <= max_len, segments > 0, stride > 0");
  }
  for (int64_t T = shortest(min_len, segments, stride); T <= max_len; T += stride) lengths_.push_back(T);
  if (lengths_.empty()) {
    throw std::invalid_argument("segment plan: no sequence length between distill.min_len=" + std::to_string(min_len) +
                                " and distill.max_len=" + std::to_string(max_len) + " is a multiple of cache.stride=" +
                                std::to_string(stride) + " with at least one stride in each of the " +
                                std::to_string(segments) + " segments");
  }
}

SegmentDraw SegmentPlan::draw(Rng& rng, int64_t longest, int64_t available) const {
  const auto drawable = std::upper_bound(lengths_.begin(), lengths_.end(), longest) - lengths_.begin();
  const int64_t drawn = lengths_[rng.uniform_int(0, std::max<int64_t>(drawable, 1) - 1)];
  return for_length(std::min(drawn, available));
}

SegmentDraw SegmentPlan::for_length(int64_t T) const {
  if (T < segments_) {
    throw std::invalid_argument("segment plan: a sequence of " + std::to_string(T) + " frames cannot hold " +
                                std::to_string(segments_) + " segments");
  }
  // Off the stride grid (a clamped T): the ends of the grid part, then T itself.
  const int64_t s = T / stride_ >= segments_ ? stride_ : 1, k = T / s;
  SegmentDraw draw;
  draw.length = T;
  for (int64_t n = 1; n < segments_; ++n) draw.ends.push_back(s * ((n * k + segments_ - 1) / segments_));
  draw.ends.push_back(T);
  return draw;
}

std::vector<int64_t> SegmentPlan::ends_for_length(int64_t episode_length) const {
  std::set<int64_t> ends;
  for (int64_t T : lengths_) {
    if (T > episode_length) break;
    for (int64_t end : for_length(T).ends) ends.insert(end);
  }
  return {ends.begin(), ends.end()};
}

std::string SegmentPlan::describe() const {
  return "segments=" + std::to_string(segments_) + " stride=" + std::to_string(stride_) +
         " min_len=" + std::to_string(min_len_) + " max_len=" + std::to_string(max_len_);
}

}  // namespace chimera::data
