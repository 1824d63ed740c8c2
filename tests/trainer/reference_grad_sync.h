#pragma once
// Reduce-after-backward: the simple reference the overlapped GradReducer is
// tested against. After backward, each parameter's gradient is all-reduced
// (one blocking collective per parameter) and multiplied by `scale`
// (1/world: the average). Missing gradients count as zeros.
#include <torch/torch.h>

#include <vector>

#include "launch/communicator.h"

namespace chimera::trainer {

void all_reduce_gradients(const std::vector<torch::Tensor>& parameters, launch::Communicator& comm, double scale);

}  // namespace chimera::trainer
