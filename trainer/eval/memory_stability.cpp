#include "trainer/eval/memory_stability.h"

#include <torch/torch.h>

#include <stdexcept>

namespace chimera::trainer {

MemoryStabilityAccumulator::MemoryStabilityAccumulator(std::vector<double> token_change_edges)
    : edges_(std::move(token_change_edges)) {
  if (!edges_.empty()) {
    if (edges_.size() < 2) throw std::invalid_argument("MemoryStabilityAccumulator: need at least 2 edges");
    for (size_t i = 1; i < edges_.size(); ++i)
      if (edges_[i] <= edges_[i - 1]) throw std::invalid_argument("MemoryStabilityAccumulator: edges must increase");
    counts_.assign(edges_.size() - 1, 0);
  }
}

void MemoryStabilityAccumulator::add_episode(const torch::Tensor& memories, int64_t first_step, bool count_tokens) {
  TORCH_CHECK(memories.dim() == 2 || memories.dim() == 3, "memory stability: memories must be (S, B, E) or (S, V)");
  TORCH_CHECK(memories.size(0) >= 2, "memory stability: need at least two memory steps");
  TORCH_CHECK(first_step >= 0, "memory stability: first_step must be >= 0");
  const auto m = (memories.dim() == 2 ? memories.unsqueeze(1) : memories).to(torch::kFloat64);  // (S, B, E)
  const int64_t S = m.size(0), B = m.size(1);
  if (tokens_ == 0) tokens_ = B;
  TORCH_CHECK(tokens_ == B, "memory stability: every episode must have the same number of tokens");

  // eta = mean over steps >= 1 of ||M_t||_1 (the initial memory M_0 is not part of the sequence).
  const int64_t skip = first_step == 0 ? 1 : 0;
  const double eta = m.slice(0, skip).abs().sum({1, 2}).mean().item<double>();
  const auto delta = (m.slice(0, 1) - m.slice(0, 0, S - 1)).abs().sum(2);  // (S-1, B): per-token L1 change
  const auto per_step = delta.sum(1).cpu();                                   // (S-1,)
  const int64_t last = first_step + S - 1;
  if (static_cast<int64_t>(update_sum_.size()) <= last) {
    update_sum_.resize(last + 1, 0.0);
    update_count_.resize(last + 1, 0);
  }
  for (int64_t i = 0; i < S - 1; ++i) {
    const int64_t t = first_step + 1 + i;
    update_sum_[t] += eta > 0 ? per_step[i].item<double>() / eta : 0.0;
    update_count_[t] += 1;
  }
  ++episodes_;

  if (!count_tokens) return;
  if (edges_.empty()) {
    const double hi = 4.0 / static_cast<double>(B);
    for (int k = 0; k <= 40; ++k) edges_.push_back(hi * k / 40.0);
    counts_.assign(40, 0);
  }
  const auto c = delta.sum(0).cpu();  // (B,) accumulated change per token
  const double total = c.sum().item<double>();
  if (total <= 0) return;  // a frozen memory has no distribution of change
  for (int64_t b = 0; b < B; ++b) {
    const double f = c[b].item<double>() / total;
    size_t k = 0;
    while (k + 2 < edges_.size() && f >= edges_[k + 1]) ++k;  // last bin takes the overflow
    if (f >= edges_.front()) counts_[k] += 1;
  }
  ++token_episodes_;
}

MemoryStability MemoryStabilityAccumulator::result() const {
  MemoryStability s;
  for (size_t t = 0; t < update_sum_.size(); ++t) {
    if (update_count_[t] == 0) continue;
    s.steps.push_back(static_cast<int64_t>(t));
    s.normalized_update_norm.push_back(update_sum_[t] / static_cast<double>(update_count_[t]));
  }
  s.episodes = episodes_;
  s.tokens = tokens_;
  s.token_change_edges = edges_;
  s.token_change_counts = counts_;
  s.token_change_episodes = token_episodes_;
  return s;
}

}  // namespace chimera::trainer
