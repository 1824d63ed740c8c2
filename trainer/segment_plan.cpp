#include "trainer/segment_plan.h"

#include <algorithm>
#include <set>
#include <stdexcept>

namespace chimera::trainer {

SegmentPlan::SegmentPlan(int64_t min_len, int64_t max_len, int64_t segments, int64_t stride)
    : min_len_(min_len), max_len_(max_len), segments_(segments), stride_(stride) {
  if (segments <= 0 || stride <= 0 || min_len <= 0 || max_len < min_len) {
    throw std::invalid_argument("segment plan: need 0 < min_len <= max_len, segments > 0, stride > 0");
  }
  const int64_t shortest = (min_len + segments - 1) / segments;
  const int64_t longest = max_len / segments;
  for (int64_t length = ((shortest + stride - 1) / stride) * stride; length <= longest; length += stride) {
    lengths_.push_back(length);
  }
  if (lengths_.empty()) {
    throw std::invalid_argument("segment plan: no segment length that is a multiple of cache.stride=" +
                                std::to_string(stride) + " fits " + std::to_string(segments) +
                                " segments between distill.min_len=" + std::to_string(min_len) +
                                " and distill.max_len=" + std::to_string(max_len));
  }
}

SegmentDraw SegmentPlan::with_segment_length(int64_t segment_length) const {
  SegmentDraw draw;
  draw.length = segment_length * segments_;
  for (int64_t n = 1; n <= segments_; ++n) draw.ends.push_back(n * segment_length);
  return draw;
}

SegmentDraw SegmentPlan::draw(uint64_t random) const {
  return with_segment_length(lengths_[random % lengths_.size()]);
}

std::vector<int64_t> SegmentPlan::ends_for_length(int64_t episode_length) const {
  std::set<int64_t> ends;
  for (int64_t length : lengths_) {
    if (length * segments_ > episode_length) break;
    for (int64_t n = 1; n <= segments_; ++n) ends.insert(n * length);
  }
  return {ends.begin(), ends.end()};
}

std::string SegmentPlan::describe() const {
  return "segments=" + std::to_string(segments_) + " stride=" + std::to_string(stride_) +
         " min_len=" + std::to_string(min_len_) + " max_len=" + std::to_string(max_len_);
}

}  // namespace chimera::trainer
