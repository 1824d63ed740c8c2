#pragma once
// Weight initialisation shared by the modules of models/ (MAE style: xavier-uniform linear
// layers, truncated-normal 0.02 tokens and embeddings). Xavier scales with the width, so the
// tiny test configs train as readily as the paper sizes.
#include <torch/torch.h>

#include "models/linear.h"

namespace chimera::models {

constexpr double kInitStd = 0.02;

// A Linear layer with xavier-uniform weight and zero bias.
Linear make_linear(int64_t in, int64_t out, bool bias = true);

// Fills `t` in place with N(0, std^2) truncated at +-2 std (no autograd).
void trunc_normal_(torch::Tensor t, double std = kInitStd);

// A LayerNorm over the last dimension (elementwise affine) with the given eps.
torch::nn::LayerNorm make_layer_norm(int64_t dim, double eps = 1e-6);

}  // namespace chimera::models
