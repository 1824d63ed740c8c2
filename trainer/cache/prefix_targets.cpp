#include "trainer/cache/prefix_targets.h"

#include <torch/torch.h>

#include "trainer/autocast.h"

namespace chimera::trainer::cache {

torch::Tensor episode_prefix_targets(models::TeacherModel& teacher, const torch::Tensor& images,
                                     const torch::Tensor& odometry, const std::vector<int64_t>& ends,
                                     int64_t prefix_batch, const torch::Device& device, bool bf16) {
  TORCH_CHECK(!ends.empty() && prefix_batch > 0, "episode_prefix_targets: no ends");
  torch::NoGradGuard no_grad;
  AutocastGuard autocast(device, bf16);
  const int64_t longest = ends.back();
  const auto obs = teacher->encode_frames(images.narrow(0, 0, longest).unsqueeze(0).to(device, true),
                                          odometry.narrow(0, 0, longest).unsqueeze(0).to(device, true));  // (1, T, D)
  std::vector<torch::Tensor> parts;
  const auto n = static_cast<int64_t>(ends.size());
  for (int64_t first = 0; first < n; first += prefix_batch) {
    const int64_t count = std::min(prefix_batch, n - first);
    const std::vector<int64_t> lengths(ends.begin() + first, ends.begin() + first + count);
    const int64_t pad = lengths.back();
    const auto prefixes = obs.narrow(1, 0, pad).expand({count, pad, obs.size(2)}).contiguous();  // (P, pad, D)
    const auto bottleneck = teacher->bottleneck(prefixes, torch::tensor(lengths, torch::kInt64).to(device));
    parts.push_back(bottleneck.to(torch::kCPU, torch::kFloat32));  // (P, S, E)
  }
  return torch::cat(parts);
}

}  // namespace chimera::trainer::cache
