#include "launch/local_communicator.h"

namespace chimera::launch {

WorkPtr LocalCommunicator::all_reduce_async(torch::Tensor tensor, ReduceOp, const std::string&) {
  TORCH_CHECK(tensor.defined(), "all_reduce: undefined tensor");
  return std::make_shared<CompletedWork>(next_seq());  // sum/avg/max/min of one rank: unchanged
}

WorkPtr LocalCommunicator::broadcast_async(torch::Tensor tensor, int root, const std::string&) {
  TORCH_CHECK(tensor.defined(), "broadcast: undefined tensor");
  if (root != 0) throw CollectiveError("broadcast: root " + std::to_string(root) + " outside a world of 1");
  return std::make_shared<CompletedWork>(next_seq());
}

torch::Tensor LocalCommunicator::all_gather(const torch::Tensor& tensor, const std::string&) {
  next_seq();
  return tensor.unsqueeze(0).clone();
}

}  // namespace chimera::launch
