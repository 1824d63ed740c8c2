#include "trainer/eval/memory_stability.h"

#include <torch/torch.h>

#include <algorithm>
#include <stdexcept>

#include "launch/communicator.h"

namespace chimera::trainer {
namespace {

constexpr int kDefaultBins = 40;

// (S, B, E) float64 on the CPU from (S, B, E) or (S, V).
torch::Tensor as_tokens(const torch::Tensor& memories) {
  return (memories.dim() == 2 ? memories.unsqueeze(1) : memories).to(torch::kCPU, torch::kFloat64).contiguous();
}

}  // namespace

MemoryStabilityAccumulator::MemoryStabilityAccumulator(std::vector<double> token_change_edges)
    : edges_(std::move(token_change_edges)) {
  if (!edges_.empty()) {
    if (edges_.size() < 2) throw std::invalid_argument("MemoryStabilityAccumulator: need at least 2 edges");
    for (size_t i = 1; i < edges_.size(); ++i)
      if (edges_[i] <= edges_[i - 1]) throw std::invalid_argument("MemoryStabilityAccumulator: edges must increase");
  }
}

void MemoryStabilityAccumulator::check_tokens(int64_t tokens) {
  if (tokens_ == 0) tokens_ = tokens;
  TORCH_CHECK(tokens_ == tokens, "memory stability: every episode must have the same number of tokens (", tokens_,
              " then ", tokens, ")");
}

int64_t MemoryStabilityAccumulator::next_order(int64_t order) const {
  if (order >= 0) return order;
  int64_t next = 0;
  for (const auto& e : episodes_) next = std::max(next, e.order + 1);
  return next;
}

void MemoryStabilityAccumulator::add_episode(const torch::Tensor& memories, int64_t first_step, bool count_tokens,
                                             int64_t order) {
  TORCH_CHECK(memories.dim() == 2 || memories.dim() == 3, "memory stability: memories must be (S, B, E) or (S, V)");
  TORCH_CHECK(memories.size(0) >= 2, "memory stability: need at least two memory steps");
  TORCH_CHECK(first_step >= 0, "memory stability: first_step must be >= 0");
  const auto m = as_tokens(memories);  // (S, B, E)
  const int64_t S = m.size(0), B = m.size(1);
  check_tokens(B);

  Episode episode;
  episode.order = next_order(order);
  // eta = mean over steps >= 1 of ||M_t||_1 (the initial memory M_0 is not part of the sequence).
  const int64_t skip = first_step == 0 ? 1 : 0;
  const double eta = m.slice(0, skip).abs().sum({1, 2}).mean().item<double>();
  const auto delta = (m.slice(0, 1) - m.slice(0, 0, S - 1)).abs().sum(2);  // (S-1, B): per-token L1 change
  const auto per_step = delta.sum(1).contiguous();                         // (S-1,)
  const double* d = per_step.data_ptr<double>();
  for (int64_t i = 0; i < S - 1; ++i) {
    episode.steps.push_back(first_step + 1 + i);
    episode.update.push_back(eta > 0 ? d[i] / eta : 0.0);
  }
  if (count_tokens) {
    episode.in_histogram = true;
    const auto c = delta.sum(0).contiguous();  // (B,) accumulated change per token
    const double total = c.sum().item<double>();
    if (total > 0) {  // a frozen memory has no distribution of change
      const double* cb = c.data_ptr<double>();
      for (int64_t b = 0; b < B; ++b) episode.token_share.push_back(cb[b] / total);
    }
  }
  episodes_.push_back(std::move(episode));
}

void MemoryStabilityAccumulator::add_sampled_episode(const std::vector<int64_t>& steps, const torch::Tensor& at,
                                                     const torch::Tensor& before, int64_t order) {
  TORCH_CHECK(!steps.empty(), "memory stability: no sampled steps");
  TORCH_CHECK(at.dim() == 3 && before.sizes() == at.sizes() && at.size(0) == static_cast<int64_t>(steps.size()),
              "memory stability: sampled memories must be (K, B, E), K = number of steps, at and before alike");
  for (size_t k = 0; k < steps.size(); ++k) {
    TORCH_CHECK(steps[k] >= 2, "memory stability: a sampled step needs a predecessor (step >= 2)");
    TORCH_CHECK(k == 0 || steps[k] > steps[k - 1], "memory stability: sampled steps must increase");
  }
  const auto a = as_tokens(at), b = as_tokens(before);  // (K, B, E)
  check_tokens(a.size(1));

  // eta over the distinct prefixes: step s - 1 may be another sampled step s'.
  const auto norm_at = a.abs().sum({1, 2}).contiguous(), norm_before = b.abs().sum({1, 2}).contiguous();
  double norm_sum = 0;
  int64_t prefixes = 0;
  for (size_t k = 0; k < steps.size(); ++k) {
    norm_sum += norm_at.data_ptr<double>()[k];
    ++prefixes;
    if (std::find(steps.begin(), steps.end(), steps[k] - 1) == steps.end()) {
      norm_sum += norm_before.data_ptr<double>()[k];
      ++prefixes;
    }
  }
  const double eta = norm_sum / static_cast<double>(prefixes);
  const auto change = (a - b).abs().sum({1, 2}).contiguous();  // (K,)
  Episode episode;
  episode.order = next_order(order);
  episode.sampled = true;
  episode.steps = steps;
  for (size_t k = 0; k < steps.size(); ++k)
    episode.update.push_back(eta > 0 ? change.data_ptr<double>()[k] / eta : 0.0);
  episodes_.push_back(std::move(episode));
}

// Record layout (float64): order, sampled, in_histogram, tokens, K, steps[K],
// update[K], n_share, share[n_share]. Steps and counts are exact in a double.
void MemoryStabilityAccumulator::merge_over(launch::Communicator& comm) {
  if (comm.size() == 1) return;
  std::vector<double> mine;
  for (const auto& e : episodes_) {
    mine.insert(mine.end(), {static_cast<double>(e.order), e.sampled ? 1.0 : 0.0, e.in_histogram ? 1.0 : 0.0,
                             static_cast<double>(tokens_), static_cast<double>(e.steps.size())});
    for (int64_t s : e.steps) mine.push_back(static_cast<double>(s));
    mine.insert(mine.end(), e.update.begin(), e.update.end());
    mine.push_back(static_cast<double>(e.token_share.size()));
    mine.insert(mine.end(), e.token_share.begin(), e.token_share.end());
  }
  const auto sizes = comm.all_gather(torch::tensor({static_cast<int64_t>(mine.size())}, torch::kInt64),
                                     "stability-sizes");  // (world, 1)
  const int64_t longest = sizes.max().item<int64_t>();
  auto padded = torch::zeros({std::max<int64_t>(longest, 1)}, torch::kFloat64);
  std::copy(mine.begin(), mine.end(), padded.data_ptr<double>());
  const auto gathered = comm.all_gather(padded, "stability-episodes").contiguous();  // (world, longest)

  std::vector<Episode> all;
  tokens_ = 0;
  for (int r = 0; r < comm.size(); ++r) {
    const double* p = gathered[r].data_ptr<double>();
    const double* end = p + sizes[r][0].item<int64_t>();
    while (p < end) {
      Episode e;
      e.order = static_cast<int64_t>(*p++);
      e.sampled = *p++ != 0;
      e.in_histogram = *p++ != 0;
      check_tokens(static_cast<int64_t>(*p++));
      const auto k = static_cast<size_t>(*p++);
      for (size_t i = 0; i < k; ++i) e.steps.push_back(static_cast<int64_t>(*p++));
      e.update.assign(p, p + k);
      p += k;
      const auto n = static_cast<size_t>(*p++);
      e.token_share.assign(p, p + n);
      p += n;
      all.push_back(std::move(e));
    }
  }
  episodes_ = std::move(all);
}

MemoryStability MemoryStabilityAccumulator::result() const {
  std::vector<const Episode*> order;
  for (const auto& e : episodes_) order.push_back(&e);
  std::stable_sort(order.begin(), order.end(), [](const Episode* a, const Episode* b) { return a->order < b->order; });

  std::vector<double> sum;
  std::vector<int64_t> count;
  MemoryStability s;
  s.tokens = tokens_;
  bool histogram = false;
  for (const Episode* e : order) {
    if (e->sampled) s.sampling = "prefixes";
    for (size_t i = 0; i < e->steps.size(); ++i) {
      const auto t = static_cast<size_t>(e->steps[i]);
      if (sum.size() <= t) {
        sum.resize(t + 1, 0.0);
        count.resize(t + 1, 0);
      }
      sum[t] += e->update[i];
      count[t] += 1;
    }
    histogram = histogram || e->in_histogram;
  }
  for (size_t t = 0; t < sum.size(); ++t) {
    if (count[t] == 0) continue;
    s.steps.push_back(static_cast<int64_t>(t));
    s.normalized_update_norm.push_back(sum[t] / static_cast<double>(count[t]));
  }
  s.episodes = static_cast<int64_t>(episodes_.size());

  s.token_change_edges = edges_;
  if (s.token_change_edges.empty() && histogram && tokens_ > 0) {
    const double hi = 4.0 / static_cast<double>(tokens_);
    for (int k = 0; k <= kDefaultBins; ++k) s.token_change_edges.push_back(hi * k / kDefaultBins);
  }
  if (!s.token_change_edges.empty()) s.token_change_counts.assign(s.token_change_edges.size() - 1, 0);
  const auto& edges = s.token_change_edges;
  for (const Episode* e : order) {
    if (e->token_share.empty()) continue;
    for (double f : e->token_share) {
      size_t k = 0;
      while (k + 2 < edges.size() && f >= edges[k + 1]) ++k;  // last bin takes the overflow
      if (f >= edges.front()) s.token_change_counts[k] += 1;
    }
    ++s.token_change_episodes;
  }
  return s;
}

}  // namespace chimera::trainer
