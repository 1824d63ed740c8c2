#pragma once
// The random-number state of one process: the default CPU generator and, when
// built with CUDA and a GPU is present, the default generator of every visible
// CUDA device. Captured at save, restored at resume so that dropout, sampling
// and augmentation continue exactly as in the uninterrupted run.
#include <torch/torch.h>

#include <vector>

namespace chimera::checkpoints {

struct RngState {
  torch::Tensor cpu;                // uint8 (ByteTensor) as Generator::get_state() returns it
  std::vector<torch::Tensor> cuda;  // one per visible CUDA device (empty without CUDA)

  // Snapshot of this process's generators (copies, safe to keep while training goes on).
  static RngState capture();
  // Sets this process's generators. A state saved with more CUDA devices than are
  // visible now restores the first ones; fewer restores those it has.
  void restore() const;
};

}  // namespace chimera::checkpoints
