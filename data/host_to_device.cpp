#include "data/host_to_device.h"

#include <torch/torch.h>

namespace chimera::data {

torch::Tensor to_device_async(const torch::Tensor& host, const torch::Device& device) {
  if (!device.is_cuda() || !host.device().is_cpu()) return host.to(device, /*non_blocking=*/true);
  const torch::Tensor source = host.is_pinned() ? host : host.pin_memory();
  return source.to(device, /*non_blocking=*/true);
}

}  // namespace chimera::data
