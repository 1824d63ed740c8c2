#pragma once
// The dense bf16 peak FLOP/s that MFU (chimera_mfu_ratio) is measured against.
#include <string>

namespace chimera::trainer {

// From the device name device_name() reports (vendor data sheets, dense bf16, no sparsity):
// H100 / H200 SXM 989 TFLOP/s, H100 PCIe 756, A100 312, B200 2250; 0 = unknown (CPUs
// included): no MFU unless monitoring.peak_flops gives one.
double known_peak_flops(const std::string& device_name);

// monitoring.peak_flops when set (> 0), else known_peak_flops(device_name).
double peak_flops_for(double configured, const std::string& device_name);

}  // namespace chimera::trainer
