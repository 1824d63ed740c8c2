#pragma once
// Randomness a training step needs per sample (MIM masks), drawn from
// (seed, step, episode) instead of the global generator, so a global batch
// split over ranks is computed exactly as on one rank.
#include <torch/types.h>

#include <cstdint>
#include <vector>

namespace chimera::launch {
class Communicator;
}

namespace chimera::trainer {

// (B, Q, P) bool, true = masked: round(ratio * P) patches per query (at least
// 1, at most P - 1), sample b's masks from a generator seeded by
// (seed, step, episodes[b]).
torch::Tensor per_sample_patch_mask(const std::vector<int64_t>& episodes, int64_t queries, int64_t patches,
                                    double ratio, uint64_t seed, int64_t step);

// (B) long: sample b's offset, uniform in [0, max_offset], from a generator seeded by
// (seed, step, episodes[b]). max_offset 0 gives zeros.
torch::Tensor per_sample_offsets(const std::vector<int64_t>& episodes, int64_t max_offset, uint64_t seed,
                                 int64_t step);

// (B, T) bool, true with probability p: sample b's row from a generator seeded by
// (seed, step, episodes[b]).
torch::Tensor per_sample_frame_mask(const std::vector<int64_t>& episodes, int64_t frames, double p, uint64_t seed,
                                    int64_t step);

// (B) float: sample b's factor exp(u), u uniform in [-ln max_factor, ln max_factor], from a
// generator seeded by (seed, step, episodes[b]). max_factor 1 gives ones.
torch::Tensor per_sample_log_uniform(const std::vector<int64_t>& episodes, double max_factor, uint64_t seed,
                                     int64_t step);

// The factor that turns this rank's mean over its `valid` queries into its share
// of the global mean over every rank's valid queries (the reducer then averages
// over ranks): local_valid * world / global_valid. One all-reduce of a count.
double global_mean_scale(const torch::Tensor& valid, launch::Communicator& comm);
// The same for several query sets (a distillation step's segments) with one all-reduce.
std::vector<double> global_mean_scales(const std::vector<torch::Tensor>& valid, launch::Communicator& comm);

}  // namespace chimera::trainer
