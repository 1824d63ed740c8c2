#pragma once
// AdamW as the paper configures it (DESIGN.md §5), one fused call per group (fused_adamw.h):
// betas (0.9, 0.99), eps 1e-15,
// decoupled weight decay 0.05 on weight matrices only (biases, norms, LayerScale
// gammas, tokens and embeddings of rank < 2 are not decayed, as in DINOv2/MAE).
#include <torch/nn/module.h>
#include "trainer/fused_adamw.h"

#include <memory>

#include "trainer/config/train_config.h"

namespace chimera::trainer {

std::unique_ptr<FusedAdamW> make_adamw(const std::vector<torch::Tensor>& decayed,
                                                const std::vector<torch::Tensor>& not_decayed,
                                                const config::OptimConfig& options);

// Splits the trainable parameters of `module` into (decayed, not decayed) and builds AdamW.
std::unique_ptr<FusedAdamW> make_adamw(torch::nn::Module& module, const config::OptimConfig& options);

}  // namespace chimera::trainer
