#pragma once
// Host -> device copies that never block the host. A copy from pageable memory is staged by
// the driver and returns only when the data has left; from page-locked memory it is a real
// asynchronous DMA that overlaps the host's next launches. The loader already builds batches
// in pinned memory (LoaderOptions::pin_memory); this covers tensors made on the host per step
// (MIM masks, packed targets).
#include <torch/types.h>

namespace chimera::data {

// `host` on `device`. For a CUDA device a pageable CPU tensor is first copied into pinned
// memory (PyTorch's caching host allocator: no cudaHostAlloc per call once warm; the block is
// not reused before the copy is done), then copied with non_blocking. For a CPU device the
// tensor itself is returned.
torch::Tensor to_device_async(const torch::Tensor& host, const torch::Device& device);

}  // namespace chimera::data
