#include "data/episode_sampler.h"

#include <cstdio>
#include <numeric>
#include <sstream>
#include <stdexcept>

#include "data/rng.h"

namespace chimera::data {

std::string SamplerState::to_string() const {
  return "epoch=" + std::to_string(epoch) + " step=" + std::to_string(step);
}

SamplerState SamplerState::from_string(const std::string& text) {
  SamplerState s;
  if (std::sscanf(text.c_str(), "epoch=%ld step=%ld", &s.epoch, &s.step) != 2 || s.epoch < 0 || s.step < 0)
    throw std::invalid_argument("sampler state: cannot parse '" + text + "' (expected 'epoch=E step=S')");
  return s;
}

EpisodeSampler::EpisodeSampler(SamplerOptions o) : options_(o) {
  if (o.num_episodes < 1) throw std::invalid_argument("sampler: no episodes");
  if (o.world < 1 || o.rank < 0 || o.rank >= o.world)
    throw std::invalid_argument("sampler: rank " + std::to_string(o.rank) + " outside world " + std::to_string(o.world));
  if (o.batch_size < 1) throw std::invalid_argument("sampler: batch_size must be >= 1");
  const int64_t per_step = o.world * o.batch_size;
  steps_ = o.drop ? o.num_episodes / per_step : (o.num_episodes + per_step - 1) / per_step;
  if (steps_ < 1)
    throw std::invalid_argument("sampler: " + std::to_string(o.num_episodes) + " episodes are fewer than world × batch = " +
                                std::to_string(per_step) + " (use data.uneven=pad)");
}

std::vector<int64_t> EpisodeSampler::epoch_order(int64_t epoch) const {
  std::vector<int64_t> order(options_.num_episodes);
  std::iota(order.begin(), order.end(), 0);
  if (!options_.shuffle) return order;
  Rng rng(mix_seed(options_.seed, static_cast<uint64_t>(epoch), 0x5A3B1E));
  for (int64_t k = options_.num_episodes - 1; k > 0; --k) std::swap(order[k], order[rng.uniform_int(0, k)]);
  return order;
}

std::vector<int64_t> EpisodeSampler::rank_indices(int64_t epoch) const {
  const auto order = epoch_order(epoch);
  const int64_t B = options_.batch_size, W = options_.world, N = options_.num_episodes;
  std::vector<int64_t> out;
  out.reserve(steps_ * B);
  for (int64_t step = 0; step < steps_; ++step)
    for (int64_t b = 0; b < B; ++b) out.push_back(order[((step * W + options_.rank) * B + b) % N]);
  return out;
}

std::vector<int64_t> EpisodeSampler::batch(const SamplerState& s) const {
  if (s.step < 0 || s.step >= steps_ || s.epoch < 0)
    throw std::invalid_argument("sampler: state " + s.to_string() + " outside an epoch of " + std::to_string(steps_) +
                                " steps");
  const auto order = epoch_order(s.epoch);
  const int64_t B = options_.batch_size, W = options_.world, N = options_.num_episodes;
  std::vector<int64_t> out(B);
  for (int64_t b = 0; b < B; ++b) out[b] = order[((s.step * W + options_.rank) * B + b) % N];
  return out;
}

SamplerState EpisodeSampler::advance(SamplerState s, int64_t n) const {
  const int64_t total = s.epoch * steps_ + s.step + n;
  return {total / steps_, total % steps_};
}

}  // namespace chimera::data
