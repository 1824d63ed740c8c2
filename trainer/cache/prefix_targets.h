#pragma once
// The builder's teacher computation for one episode: its frames are encoded
// once, and the prefixes o_1..o_e for all requested ends e go through the
// transformer `prefix_batch` at a time, padded to the longest prefix of the
// forward with key-padding masks (teacher->bottleneck(obs, lengths)). Only the
// episode's own prefixes share a forward, so a target never depends on which
// rank, chunk or other episodes it was computed with (the shards of any world
// size hold the same bytes). Equal to the live teacher (trainer/teacher_targets.h)
// up to float rounding.
#include <torch/types.h>

#include <vector>

#include "models/teacher_model.h"

namespace chimera::trainer::cache {

// images (T, 3, S, S) float32 normalized, odometry (T, 7) with odometry[0] = identity,
// ends ascending, ends.back() <= T -> (ends, S_tokens, E) float32 on CPU.
// bf16 autocast on CUDA when `bf16`.
torch::Tensor episode_prefix_targets(models::TeacherModel& teacher, const torch::Tensor& images,
                                     const torch::Tensor& odometry, const std::vector<int64_t>& ends,
                                     int64_t prefix_batch, const torch::Device& device, bool bf16);

}  // namespace chimera::trainer::cache
