#include "trainer/eval/accuracy.h"

#include <torch/torch.h>

#include "models/pose.h"

namespace chimera::trainer {

PoseErrors pose_errors(const torch::Tensor& pred12, const torch::Tensor& true_t, const torch::Tensor& true_R) {
  TORCH_CHECK(pred12.dim() == 2 && pred12.size(1) == 12, "pose_errors: pred12 must be (N, 12)");
  const auto pred = models::split_pose12(pred12.to(torch::kFloat64));
  PoseErrors errors;
  errors.translation_m = models::translation_error(pred.translation, true_t.to(torch::kFloat64));
  errors.rotation_deg = models::rotation_error_deg(pred.rotation, true_R.to(torch::kFloat64));
  return errors;
}

std::array<int64_t, 3> count_within(const PoseErrors& errors) {
  std::array<int64_t, 3> counts{};
  for (size_t i = 0; i < kThresholds.size(); ++i) {
    const auto ok = errors.translation_m.lt(kThresholds[i].metres) & errors.rotation_deg.lt(kThresholds[i].degrees);
    counts[i] = ok.sum().item<int64_t>();
  }
  return counts;
}

void AccuracyCounter::add(const PoseErrors& errors) {
  const auto counts = count_within(errors);
  for (size_t i = 0; i < counts.size(); ++i) within[i] += counts[i];
  total += errors.translation_m.numel();
}

std::array<double, 3> AccuracyCounter::percent() const {
  std::array<double, 3> out{};
  for (size_t i = 0; i < out.size(); ++i) {
    out[i] = total ? 100.0 * static_cast<double>(within[i]) / static_cast<double>(total) : 0.0;
  }
  return out;
}

}  // namespace chimera::trainer
