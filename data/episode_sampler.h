#pragma once
// Distributed episode sampler: a pure function of (num_episodes, rank, world,
// seed, epoch) — no MPI, no communication; every rank computes the same global
// order and takes its share.
//
// Epoch e: the global order is a Fisher–Yates shuffle of 0..N−1 seeded by
// (seed, e) (identity if !shuffle). Batch `step` of rank r is the slice
// [(step·world + r)·B, … + B) of that order, B = batch_size (per rank), so the
// ranks' batches at a step are disjoint and their union over an epoch is the
// whole order. Every rank gets exactly steps_per_epoch() batches:
//   pad:  ceil(N / (world·B)) steps, the order wrapped around to fill the last one
//         (the only repeats of the epoch);
//   drop: floor(N / (world·B)) steps, the tail of the order is not used this epoch.
// Position = SamplerState {epoch, step}: save it with the checkpoint; a sampler
// given the same options and state continues with exactly the same batches.
#include <cstdint>
#include <string>
#include <vector>

namespace chimera::data {

struct SamplerOptions {
  int64_t num_episodes = 0;  // N
  int64_t rank = 0, world = 1;
  uint64_t seed = 0;
  int64_t batch_size = 1;    // per rank
  bool shuffle = true;
  bool drop = false;         // false: pad, true: drop (config data.uneven)
};

struct SamplerState {
  int64_t epoch = 0;
  int64_t step = 0;  // batches of this epoch already consumed
  bool operator==(const SamplerState& o) const { return epoch == o.epoch && step == o.step; }
  bool operator!=(const SamplerState& o) const { return !(*this == o); }
  std::string to_string() const;                      // "epoch=E step=S"
  static SamplerState from_string(const std::string& text);  // throws std::invalid_argument
};

class EpisodeSampler {
 public:
  explicit EpisodeSampler(SamplerOptions options);  // throws std::invalid_argument on bad options

  const SamplerOptions& options() const { return options_; }
  int64_t steps_per_epoch() const { return steps_; }
  // Global order of epoch e (all ranks): a permutation of 0..N−1.
  std::vector<int64_t> epoch_order(int64_t epoch) const;
  // This rank's episodes over the whole epoch, batch after batch (steps_per_epoch · B).
  std::vector<int64_t> rank_indices(int64_t epoch) const;
  // This rank's batch at `state` (state.step < steps_per_epoch()).
  std::vector<int64_t> batch(const SamplerState& state) const;
  // The position n batches later (rolls over epochs).
  SamplerState advance(SamplerState state, int64_t n = 1) const;

 private:
  SamplerOptions options_;
  int64_t steps_ = 0;
};

}  // namespace chimera::data
