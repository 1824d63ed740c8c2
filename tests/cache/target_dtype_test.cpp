// Storage dtypes: the documented rounding bounds hold (and are attained closely,
// so the bound is not vacuous); float32 is exact; overflow is refused.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>

#include "trainer/cache/cache_error.h"
#include "trainer/cache/target_dtype.h"

namespace chimera::trainer::cache {
namespace {

// Values like a LayerNorm'd bottleneck: O(1), a few large, none tiny.
torch::Tensor sample_targets() {
  torch::manual_seed(3);
  auto x = torch::randn({64, 4, 64}) * 3.0;
  x = torch::where(x.abs() < 1e-3, torch::full_like(x, 1e-3), x);
  return x;
}

double max_relative_error(const torch::Tensor& x, TargetDtype dtype) {
  const auto back = decode_targets(encode_targets(x, dtype, "test"));
  return ((back - x).abs() / x.abs()).max().item<double>();
}

TEST(TargetDtype, Float32IsExact) {
  const auto x = sample_targets();
  EXPECT_TRUE(torch::equal(decode_targets(encode_targets(x, TargetDtype::kFloat32, "t")), x));
  EXPECT_EQ(relative_error_bound(TargetDtype::kFloat32), 0.0);
}

TEST(TargetDtype, Float16RoundTripIsWithinTheDocumentedBound) {
  const auto x = sample_targets();
  const double error = max_relative_error(x, TargetDtype::kFloat16);
  EXPECT_LE(error, relative_error_bound(TargetDtype::kFloat16));  // 2^-11 = 4.9e-4
  EXPECT_GT(error, 0.5 * relative_error_bound(TargetDtype::kFloat16));
  // What that means for L_dist: |L1(m, x̂) - L1(m, x)| <= sum |x - x̂| <= 2^-11 * sum |x|.
  const auto m = torch::zeros_like(x);
  const auto back = decode_targets(encode_targets(x, TargetDtype::kFloat16, "t"));
  const double loss_error = std::abs((m - back).abs().sum().item<double>() - (m - x).abs().sum().item<double>());
  EXPECT_LE(loss_error, relative_error_bound(TargetDtype::kFloat16) * x.abs().sum().item<double>());
}

TEST(TargetDtype, BFloat16RoundTripIsWithinTheDocumentedBound) {
  const auto x = sample_targets();
  const double error = max_relative_error(x, TargetDtype::kBFloat16);
  EXPECT_LE(error, relative_error_bound(TargetDtype::kBFloat16));  // 2^-8 = 3.9e-3
  EXPECT_GT(error, 0.5 * relative_error_bound(TargetDtype::kBFloat16));
  // Stored as the upper 16 bits of the float32 pattern (FORMAT.md).
  const auto one = encode_targets(torch::ones({1, 1, 1}), TargetDtype::kBFloat16, "t");
  EXPECT_EQ(*reinterpret_cast<const uint16_t*>(one.data_ptr()), 0x3F80);
}

TEST(TargetDtype, Float16OverflowIsRefusedNamingTheTarget) {
  const auto x = torch::full({1, 1, 2}, 70000.0);
  try {
    encode_targets(x, TargetDtype::kFloat16, "episode 7");
    FAIL() << "no error";
  } catch (const CacheError& e) {
    EXPECT_NE(std::string(e.what()).find("episode 7"), std::string::npos) << e.what();
  }
  EXPECT_NO_THROW(encode_targets(x, TargetDtype::kBFloat16, "episode 7"));
}

TEST(TargetDtype, NamesRoundTrip) {
  for (auto d : {TargetDtype::kFloat32, TargetDtype::kFloat16, TargetDtype::kBFloat16}) {
    EXPECT_EQ(parse_dtype(dtype_name(d)), d);
  }
  EXPECT_THROW(parse_dtype("int8"), CacheError);
}

}  // namespace
}  // namespace chimera::trainer::cache
