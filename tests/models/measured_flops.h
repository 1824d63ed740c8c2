#pragma once
// Matrix-product FLOPs of what a function runs on the CPU, from the Kineto profiler's recorded
// input shapes: 2MKN per mm / addmm / bmm / baddbmm, 4·B·H·L·S·D per scaled_dot_product_attention
// (QK^T and AV; the matmuls a math SDPA runs inside it are not counted twice), and 2·N·O·C·kh·kw
// per output position of a conv2d whose stride is its kernel (the ViT's patch embedding, the
// only convolution in the models). The same
// convention as models/model_stats.h, counted from what actually ran instead of a formula.
#include <torch/csrc/autograd/profiler_kineto.h>

#include <functional>
#include <set>
#include <string>
#include <utility>
#include <vector>

namespace chimera::models::testing {

inline double measured_matmul_flops(const std::function<void()>& fn) {
  namespace prof = torch::profiler::impl;
  const std::set<prof::ActivityType> activities = {prof::ActivityType::CPU};
  const prof::ProfilerConfig config(prof::ProfilerState::KINETO, /*report_input_shapes=*/true);
  torch::autograd::profiler::prepareProfiler(config, activities);
  torch::autograd::profiler::enableProfiler(config, activities);
  fn();
  const auto result = torch::autograd::profiler::disableProfiler();
  auto dims = [](const std::vector<int64_t>& s) {
    double p = 1;
    for (int64_t v : s) p *= static_cast<double>(v);
    return p;
  };
  std::vector<std::pair<uint64_t, uint64_t>> attention;  // [start, end) of each SDPA call
  double total = 0;
  for (const auto& e : result->events()) {
    if (e.name() != "aten::scaled_dot_product_attention" || !e.hasShapes()) continue;
    const auto& q = e.shapes()[0];
    const auto& k = e.shapes()[1];  // (..., L, D) and (..., S, D)
    total += 4.0 * dims(q) * static_cast<double>(k[k.size() - 2]);
    attention.emplace_back(e.startNs(), e.endNs());
  }
  auto inside_attention = [&](const auto& e) {
    for (const auto& [s, t] : attention)
      if (e.startNs() >= s && e.endNs() <= t) return true;
    return false;
  };
  for (const auto& e : result->events()) {
    const std::string name = e.name();
    if (name == "aten::conv2d" && e.hasShapes()) {
      const auto& x = e.shapes()[0];
      const auto& w = e.shapes()[1];  // x (N, C, H, W), w (O, C, kh, kw), stride = (kh, kw)
      const double positions = static_cast<double>((x[2] / w[2]) * (x[3] / w[3]));
      total += 2.0 * static_cast<double>(x[0]) * dims(w) * positions;
      continue;
    }
    const bool two_operand = name == "aten::mm" || name == "aten::bmm";
    const bool with_bias = name == "aten::addmm" || name == "aten::baddbmm";
    if ((!two_operand && !with_bias) || !e.hasShapes() || inside_attention(e)) continue;
    const auto& a = e.shapes()[with_bias ? 1 : 0];
    const auto& b = e.shapes()[with_bias ? 2 : 1];  // a (..., M, K), b (..., K, N)
    total += 2.0 * dims(a) * static_cast<double>(b.back());
  }
  return total;
}

}  // namespace chimera::models::testing
