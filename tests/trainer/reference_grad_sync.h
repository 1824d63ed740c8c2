#pragma once
// Reduce-after-backward: the simple reference the overlapped GradReducer is
// tested against. After backward, each parameter's gradient is all-reduced
// (one blocking collective per parameter) and multiplied by `scale`
// (1/world: the average). Missing gradients count as zeros. Only the tests use it,
// so it lives here, header-only like the other test helpers.
#include <torch/torch.h>

#include <vector>

#include "launch/communicator.h"

namespace chimera::trainer {

inline void all_reduce_gradients(const std::vector<torch::Tensor>& parameters, launch::Communicator& comm,
                                 double scale) {
  torch::NoGradGuard no_grad;
  for (const auto& p : parameters) {
    if (!p.requires_grad()) continue;
    if (!p.grad().defined()) p.mutable_grad() = torch::zeros_like(p);
    auto g = p.grad().contiguous();
    comm.all_reduce(g, launch::ReduceOp::kSum, "reference gradient");
    g.mul_(scale);
    if (!g.is_same(p.grad())) p.mutable_grad().copy_(g);
  }
}

}  // namespace chimera::trainer
