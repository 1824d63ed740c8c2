#pragma once
// bf16 autocast on CUDA for a scope, for the graphed steps (models/student_step_graph.h,
// models/training_update_graph.h; the models library cannot use trainer/autocast.h). With
// cache = false autocast keeps no weight casts: a captured graph never refers to a cached cast,
// and a no-grad forward never leaves a gradient-less cast for a later recompute to pick up.
#include <ATen/autocast_mode.h>

namespace chimera::models {

class StepAutocast {
 public:
  StepAutocast(bool on, bool cache) : on_(on) {
    if (!on_) return;
    prev_enabled_ = at::autocast::is_autocast_enabled(c10::DeviceType::CUDA);
    prev_dtype_ = at::autocast::get_autocast_dtype(c10::DeviceType::CUDA);
    prev_cache_ = at::autocast::is_autocast_cache_enabled();
    at::autocast::set_autocast_enabled(c10::DeviceType::CUDA, true);
    at::autocast::set_autocast_dtype(c10::DeviceType::CUDA, at::kBFloat16);
    at::autocast::set_autocast_cache_enabled(cache);
  }
  ~StepAutocast() {
    if (!on_) return;
    at::autocast::set_autocast_enabled(c10::DeviceType::CUDA, prev_enabled_);
    at::autocast::set_autocast_dtype(c10::DeviceType::CUDA, prev_dtype_);
    at::autocast::set_autocast_cache_enabled(prev_cache_);
    at::autocast::clear_cache();
  }
  StepAutocast(const StepAutocast&) = delete;
  StepAutocast& operator=(const StepAutocast&) = delete;

 private:
  bool on_;
  bool prev_enabled_ = false, prev_cache_ = true;
  at::ScalarType prev_dtype_ = at::kBFloat16;
};

}  // namespace chimera::models
