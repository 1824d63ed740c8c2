#pragma once
// How targets are stored (cache.dtype): float32, float16 (IEEE half) or
// bfloat16. HDF5 has no bfloat16 type, so bfloat16 targets are stored as the
// raw 16-bit patterns in a uint16 dataset (attribute `chimera_dtype` =
// "bfloat16"; value = the upper half of the float32 bit pattern, rounded to
// nearest even). Conversion from float32 rounds to nearest:
//   float16:  |x − x̂| ≤ 2^-11·|x| (normal range, |x| < 65504; ≥ 2^-24 absolute below 6.1e-5)
//   bfloat16: |x − x̂| ≤ 2^-8·|x|
//   float32:  exact.
#include <torch/types.h>

#include <cstdint>
#include <string>

namespace chimera::trainer::cache {

enum class TargetDtype { kFloat32, kFloat16, kBFloat16 };

TargetDtype parse_dtype(const std::string& name);  // throws CacheError
std::string dtype_name(TargetDtype dtype);
int64_t dtype_bytes(TargetDtype dtype);
// The torch dtype whose memory layout is the stored bytes.
torch::ScalarType torch_dtype(TargetDtype dtype);
// The relative rounding bound quoted above (0 for float32).
double relative_error_bound(TargetDtype dtype);

// float32 (R, S, E) -> the stored representation, contiguous on CPU. Throws
// CacheError (naming `what`) when a value is not finite after conversion
// (e.g. |x| > 65504 in float16).
torch::Tensor encode_targets(const torch::Tensor& targets, TargetDtype dtype, const std::string& what);
// The stored representation (any of the three) -> float32.
torch::Tensor decode_targets(const torch::Tensor& stored);

}  // namespace chimera::trainer::cache
