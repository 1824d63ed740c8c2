#pragma once
// The world-size-1 communicator: every collective is the identity, on any
// device, and needs no MPI. Keeps distributed code unchanged at world size 1.
#include "launch/communicator.h"

namespace chimera::launch {

class LocalCommunicator : public Communicator {
 public:
  explicit LocalCommunicator(torch::DeviceType device_type = torch::kCPU) : device_type_(device_type) {}

  int rank() const override { return 0; }
  int size() const override { return 1; }
  std::string backend() const override { return "local"; }
  torch::DeviceType device_type() const override { return device_type_; }

  WorkPtr all_reduce_async(torch::Tensor tensor, ReduceOp op, const std::string& tag) override;
  WorkPtr broadcast_async(torch::Tensor tensor, int root, const std::string& tag) override;
  torch::Tensor all_gather(const torch::Tensor& tensor, const std::string& tag) override;
  void barrier() override { next_seq(); }

 private:
  torch::DeviceType device_type_;
};

}  // namespace chimera::launch
