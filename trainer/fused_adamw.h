#pragma once
// torch::optim::AdamW whose step() updates every parameter of a group in one ATen call
// (at::_fused_adamw_, the kernel behind PyTorch's `AdamW(fused=True)`, on CPU and CUDA)
// instead of ~8 ops per parameter: a teacher of ~180 parameter tensors issued ~5 900 ops per
// optimizer step, which on a GPU cost more host time than the whole forward.
//
// Same state (AdamWParamState: step, exp_avg, exp_avg_sq), options, param groups, save()
// and load() as torch::optim::AdamW, so checkpoints move between the two and the LR
// schedule sets group lr as before. Same update, rounding aside (tests: within 1e-6):
//   p *= 1 - lr*wd;  m = b1 m + (1-b1) g;  v = b2 v + (1-b2) g^2;
//   p -= lr/(1-b1^k) * m / (sqrt(v)/sqrt(1-b2^k) + eps)            (k = the parameter's step)
// Parameters without a gradient are skipped (their step does not advance). amsgrad is not
// supported (the paper's optimizer does not use it).

#include <torch/optim/adamw.h>

namespace chimera::trainer {

class FusedAdamW : public torch::optim::AdamW {
 public:
  using torch::optim::AdamW::AdamW;

  torch::Tensor step(LossClosure closure = nullptr) override;
};

}  // namespace chimera::trainer
