#pragma once
// Mem-RPE accuracies (DESIGN.md §5): the fraction of queries whose translation
// error is below d metres AND whose rotation error (after SVD projection onto
// SO(3)) is below a degrees, for the paper's three thresholds.
#include <torch/types.h>

#include <array>
#include <string>

namespace chimera::trainer {

struct Threshold {
  double metres;
  double degrees;
  const char* name;  // label used in reports and metrics, e.g. "1m_10deg"
};
inline constexpr std::array<Threshold, 3> kThresholds = {{
    {1.0, 10.0, "1m_10deg"},
    {1.0, 90.0, "1m_90deg"},
    {2.0, 90.0, "2m_90deg"},
}};

// Per-query errors of a batch of predictions.
struct PoseErrors {
  torch::Tensor translation_m;  // (N,)
  torch::Tensor rotation_deg;   // (N,)
};

// pred12 (N, 12) = decoder outputs (t, R row-major); true_t (N, 3); true_R (N, 3, 3).
PoseErrors pose_errors(const torch::Tensor& pred12, const torch::Tensor& true_t, const torch::Tensor& true_R);

// Number of queries within each threshold (strictly below both limits).
std::array<int64_t, 3> count_within(const PoseErrors& errors);

// Running totals that can be merged across ranks (sum of counts and of queries).
struct AccuracyCounter {
  std::array<int64_t, 3> within{0, 0, 0};
  int64_t total = 0;

  void add(const PoseErrors& errors);
  // Percentages in [0, 100]; 0 when nothing was counted.
  std::array<double, 3> percent() const;
};

}  // namespace chimera::trainer
