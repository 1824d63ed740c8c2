#include "trainer/peak_flops.h"

namespace chimera::trainer {
namespace {

bool has(const std::string& name, const char* part) { return name.find(part) != std::string::npos; }

}  // namespace

double known_peak_flops(const std::string& name) {
  if (has(name, "H100") && has(name, "PCIe")) return 756e12;
  if (has(name, "H100") || has(name, "H200") || has(name, "GH200")) return 989e12;
  if (has(name, "A100")) return 312e12;
  if (has(name, "B200")) return 2250e12;
  return 0.0;
}

double peak_flops_for(double configured, const std::string& device_name) {
  return configured > 0 ? configured : known_peak_flops(device_name);
}

}  // namespace chimera::trainer
