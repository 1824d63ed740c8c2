#include "trainer/grad_sync.h"

namespace chimera::trainer {

void all_reduce_gradients(const std::vector<torch::Tensor>& parameters, launch::Communicator& comm, double scale) {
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
