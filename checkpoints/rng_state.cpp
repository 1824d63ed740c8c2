#include "checkpoints/rng_state.h"

#include <ATen/core/Generator.h>
#include <ATen/CPUGeneratorImpl.h>

#include <mutex>

namespace chimera::checkpoints {

RngState RngState::capture() {
  RngState state;
  {
    auto gen = at::detail::getDefaultCPUGenerator();
    std::lock_guard<std::mutex> lock(gen.mutex());
    state.cpu = gen.get_state().clone();
  }
#ifdef CHIMERA_HAS_CUDA
  // Goes through the generic Context so no CUDA header is needed; a CUDA build
  // on a machine without a GPU simply has no devices here.
  if (torch::cuda::is_available()) {
    for (int64_t i = 0; i < static_cast<int64_t>(torch::cuda::device_count()); ++i) {
      auto gen = at::globalContext().defaultGenerator(c10::Device(c10::kCUDA, static_cast<c10::DeviceIndex>(i)));
      std::lock_guard<std::mutex> lock(gen.mutex());
      state.cuda.push_back(gen.get_state().clone());
    }
  }
#endif
  return state;
}

void RngState::restore() const {
  if (cpu.defined()) {
    auto gen = at::detail::getDefaultCPUGenerator();
    std::lock_guard<std::mutex> lock(gen.mutex());
    gen.set_state(cpu);
  }
#ifdef CHIMERA_HAS_CUDA
  if (!cuda.empty() && torch::cuda::is_available()) {
    const auto devices = static_cast<size_t>(torch::cuda::device_count());
    for (size_t i = 0; i < cuda.size() && i < devices; ++i) {
      auto gen = at::globalContext().defaultGenerator(c10::Device(c10::kCUDA, static_cast<c10::DeviceIndex>(i)));
      std::lock_guard<std::mutex> lock(gen.mutex());
      gen.set_state(cuda[i]);
    }
  }
#endif
}

}  // namespace chimera::checkpoints
