// The peak FLOP/s MFU is measured against (trainer/peak_flops.h).
#include <gtest/gtest.h>

#include "trainer/peak_flops.h"

namespace chimera::trainer {
namespace {

TEST(PeakFlops, KnownGpusByTheNamesCudaReports) {
  EXPECT_DOUBLE_EQ(known_peak_flops("NVIDIA H100 80GB HBM3"), 989e12);
  EXPECT_DOUBLE_EQ(known_peak_flops("NVIDIA H100 PCIe"), 756e12);
  EXPECT_DOUBLE_EQ(known_peak_flops("NVIDIA H200"), 989e12);
  EXPECT_DOUBLE_EQ(known_peak_flops("NVIDIA A100-SXM4-80GB"), 312e12);
  EXPECT_DOUBLE_EQ(known_peak_flops("cpu (2 threads)"), 0.0);  // no MFU on a CPU unless stated
  EXPECT_DOUBLE_EQ(known_peak_flops("NVIDIA GeForce RTX 4090"), 0.0);
}

TEST(PeakFlops, AConfiguredPeakWins) {
  EXPECT_DOUBLE_EQ(peak_flops_for(1e11, "cpu (2 threads)"), 1e11);
  EXPECT_DOUBLE_EQ(peak_flops_for(5e14, "NVIDIA H100 80GB HBM3"), 5e14);
  EXPECT_DOUBLE_EQ(peak_flops_for(0, "NVIDIA H100 80GB HBM3"), 989e12);
}

}  // namespace
}  // namespace chimera::trainer
