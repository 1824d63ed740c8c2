#pragma once
// Training losses (DESIGN.md §5) and their reductions.
#include <torch/torch.h>

namespace chimera::models {

// (..., 3), (..., 3, 3) -> (..., 12) = t (3) + R row-major (9): the pose decoder's layout
// (models::split_pose12 in pose.h is the inverse).
torch::Tensor pack_pose12(const torch::Tensor& translation, const torch::Tensor& rotation);

// L_RPE: per query  |t - t*|_1 + |R - R*|_1  = sum of the 12 absolute differences (R as its 9
// raw outputs, no projection); reduced as the MEAN over queries (over the valid ones if `valid`
// is given, 0 if none is valid).
//   pred (..., 12), target (..., 12), valid (...) bool or undefined -> scalar
torch::Tensor rpe_loss(const torch::Tensor& pred, const torch::Tensor& target, const torch::Tensor& valid = {});

// L_dist: per sample the sum of |M - B̃| over all S*E values (61,440 at paper size); reduced as
// the MEAN over the batch of these per-sample sums.
//   memory (B, S, E), target (B, S, E) -> scalar
torch::Tensor distillation_loss(const torch::Tensor& memory, const torch::Tensor& target);

// images (..., C, H, W) -> (..., P, p*p*C): patches row-major over the (H/p, W/p) grid (the ViT's
// token order), pixels inside a patch ordered (py, px, c).
torch::Tensor patchify(const torch::Tensor& images, int64_t patch_size);

// Per-patch normalised pixel targets: patchify, then per patch (x - mean) / sqrt(var + eps)
// over its p*p*C values (MAE).  (..., C, H, W) -> (..., P, p*p*C)
torch::Tensor mim_targets(const torch::Tensor& images, int64_t patch_size, double eps = 1e-6);

// L_MIM: mean squared error against mim_targets over the MASKED patches only (mean over the
// pixels of a patch, then mean over all masked patches in the batch).
//   pred (..., P, p*p*C), images (..., C, H, W), mask (..., P) bool true = masked -> scalar
torch::Tensor mim_loss(const torch::Tensor& pred, const torch::Tensor& images, const torch::Tensor& mask,
                       int64_t patch_size);

}  // namespace chimera::models
