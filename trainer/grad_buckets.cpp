#include "trainer/grad_buckets.h"

#include <algorithm>

namespace chimera::trainer {

std::vector<GradBucket> assign_grad_buckets(const std::vector<torch::Tensor>& params, int64_t first_bucket_bytes,
                                            int64_t bucket_bytes) {
  TORCH_CHECK(first_bucket_bytes > 0 && bucket_bytes > 0, "gradient bucket sizes must be > 0");
  std::vector<GradBucket> buckets;
  // Open bucket per (dtype, device): mixed models do not interleave kinds in one flat buffer.
  std::vector<size_t> open;  // indices into buckets
  for (size_t k = params.size(); k-- > 0;) {
    const auto& p = params[k];
    GradBucket* bucket = nullptr;
    for (size_t b : open) {
      if (buckets[b].dtype == p.scalar_type() && buckets[b].device == p.device()) bucket = &buckets[b];
    }
    if (!bucket) {
      buckets.push_back(GradBucket{{}, {}, 0, p.scalar_type(), p.device()});
      open.push_back(buckets.size() - 1);
      bucket = &buckets.back();
    }
    bucket->params.push_back(k);
    bucket->offsets.push_back(bucket->numel);
    bucket->numel += p.numel();
    const size_t index = static_cast<size_t>(bucket - buckets.data());
    const int64_t cap = index == 0 ? first_bucket_bytes : bucket_bytes;
    if (bucket->numel * static_cast<int64_t>(c10::elementSize(bucket->dtype)) >= cap) {
      open.erase(std::remove(open.begin(), open.end(), index), open.end());
    }
  }
  return buckets;
}

}  // namespace chimera::trainer
