#pragma once
// How the gradient reducer groups parameters into flat all-reduce buckets
// (PyTorch DDP's layout): in reverse parameter order, the order in which
// backward produces gradients, so the first bucket fills first; the first
// bucket is small (first_bucket_bytes) so communication starts early, the
// others about bucket_bytes; a bucket holds one dtype and device. The layout
// is a pure function of the parameter list, hence identical on every rank that
// has the same model (checked by GradReducer::broadcast_parameters).
#include <torch/torch.h>

#include <cstdint>
#include <vector>

namespace chimera::trainer {

struct GradBucket {
  std::vector<size_t> params;    // indices into the parameter list, in ready order
  std::vector<int64_t> offsets;  // element offset of each of them in the flat buffer
  int64_t numel = 0;             // flat buffer length
  torch::ScalarType dtype = torch::kFloat;
  torch::Device device{torch::kCPU};
};

// A bucket is closed once it reaches its cap; a parameter larger than the cap
// gets a bucket of its own. Every parameter is in exactly one bucket.
std::vector<GradBucket> assign_grad_buckets(const std::vector<torch::Tensor>& params, int64_t first_bucket_bytes,
                                            int64_t bucket_bytes);

}  // namespace chimera::trainer
