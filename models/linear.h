#pragma once
// torch::nn::Linear with a forward through at::linear. The C++ frontend's functional linear
// runs an input of more than 2 dimensions as matmul + a separate in-place bias add (one more
// kernel and one more pass over the output, in forward and in every recompute); at::linear
// flattens a contiguous input and runs one addmm with the bias in the GEMM's epilogue, as
// PyTorch's Python nn.Linear does. Same parameters ("weight" (out, in), "bias" (out)), options
// and state-dict names; module->as<torch::nn::Linear>() still finds it.
//   x (..., in) -> (..., out)
#include <torch/torch.h>

namespace chimera::models {

class LinearImpl : public torch::nn::LinearImpl {
 public:
  using torch::nn::LinearImpl::LinearImpl;
  torch::Tensor forward(const torch::Tensor& input) { return at::linear(input, weight, bias); }
};
TORCH_MODULE(Linear);

}  // namespace chimera::models
