#include "trainer/cache/target_dtype.h"

#include <torch/torch.h>

#include "trainer/cache/cache_error.h"

namespace chimera::trainer::cache {

TargetDtype parse_dtype(const std::string& name) {
  if (name == "float32") return TargetDtype::kFloat32;
  if (name == "float16") return TargetDtype::kFloat16;
  if (name == "bfloat16") return TargetDtype::kBFloat16;
  throw CacheError("unknown target dtype '" + name + "' (must be float32|float16|bfloat16)");
}

std::string dtype_name(TargetDtype dtype) {
  switch (dtype) {
    case TargetDtype::kFloat32: return "float32";
    case TargetDtype::kFloat16: return "float16";
    case TargetDtype::kBFloat16: return "bfloat16";
  }
  return "?";
}

int64_t dtype_bytes(TargetDtype dtype) { return dtype == TargetDtype::kFloat32 ? 4 : 2; }

torch::ScalarType torch_dtype(TargetDtype dtype) {
  switch (dtype) {
    case TargetDtype::kFloat32: return torch::kFloat32;
    case TargetDtype::kFloat16: return torch::kFloat16;
    case TargetDtype::kBFloat16: return torch::kBFloat16;
  }
  return torch::kFloat32;
}

double relative_error_bound(TargetDtype dtype) {
  switch (dtype) {
    case TargetDtype::kFloat32: return 0.0;
    case TargetDtype::kFloat16: return 1.0 / 2048.0;
    case TargetDtype::kBFloat16: return 1.0 / 256.0;
  }
  return 0.0;
}

torch::Tensor encode_targets(const torch::Tensor& targets, TargetDtype dtype, const std::string& what) {
  auto stored = targets.detach().to(torch::kCPU, torch::kFloat32).to(torch_dtype(dtype)).contiguous();
  if (!torch::isfinite(stored).all().item<bool>()) {
    throw CacheError(what + ": a target value is not finite in " + dtype_name(dtype) +
                     (dtype == TargetDtype::kFloat16 ? " (|x| > 65504?); use cache.dtype=bfloat16 or float32" : ""));
  }
  return stored;
}

torch::Tensor decode_targets(const torch::Tensor& stored) { return stored.to(torch::kFloat32); }

}  // namespace chimera::trainer::cache
