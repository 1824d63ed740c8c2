#pragma once
// bf16 autocast for a scope on CUDA (fp32 master weights stay untouched); a
// no-op on CPU or when disabled. Restores the previous state on exit.
#include <ATen/autocast_mode.h>
#include <c10/core/Device.h>

namespace chimera::trainer {

class AutocastGuard {
 public:
  AutocastGuard(const c10::Device& device, bool bf16) : active_(bf16 && device.is_cuda()) {
    if (!active_) return;
    previous_enabled_ = at::autocast::is_autocast_enabled(c10::DeviceType::CUDA);
    previous_dtype_ = at::autocast::get_autocast_dtype(c10::DeviceType::CUDA);
    at::autocast::set_autocast_enabled(c10::DeviceType::CUDA, true);
    at::autocast::set_autocast_dtype(c10::DeviceType::CUDA, at::kBFloat16);
  }
  ~AutocastGuard() {
    if (!active_) return;
    at::autocast::set_autocast_enabled(c10::DeviceType::CUDA, previous_enabled_);
    at::autocast::set_autocast_dtype(c10::DeviceType::CUDA, previous_dtype_);
    at::autocast::clear_cache();
  }
  AutocastGuard(const AutocastGuard&) = delete;
  AutocastGuard& operator=(const AutocastGuard&) = delete;

 private:
  bool active_;
  bool previous_enabled_ = false;
  at::ScalarType previous_dtype_ = at::kBFloat16;
};

}  // namespace chimera::trainer
