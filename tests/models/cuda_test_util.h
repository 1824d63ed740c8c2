#pragma once
// Shared by the models tests that need a GPU: they skip without one (CPU CI compiles them),
// and Bf16 enables CUDA bf16 autocast for a scope (the trainer's AutocastGuard, without
// depending on trainer/).
#include <ATen/autocast_mode.h>
#include <gtest/gtest.h>
#include <torch/cuda.h>

#define SKIP_WITHOUT_CUDA() \
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device"

namespace chimera::models::testing {

struct Bf16 {
  Bf16() {
    at::autocast::set_autocast_enabled(c10::DeviceType::CUDA, true);
    at::autocast::set_autocast_dtype(c10::DeviceType::CUDA, at::kBFloat16);
  }
  ~Bf16() {
    at::autocast::set_autocast_enabled(c10::DeviceType::CUDA, false);
    at::autocast::clear_cache();
  }
};

}  // namespace chimera::models::testing
