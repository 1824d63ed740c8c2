#include "checkpoints/checkpoint_diff.h"

#include <algorithm>
#include <map>
#include <stdexcept>

namespace chimera::checkpoints {

CheckpointDiff CheckpointDiff::compute(const Checkpoint& a, const Checkpoint& b) {
  const std::string names = "A=" + a.dir().string() + ", B=" + b.dir().string();
  auto modules_a = a.module_names(), modules_b = b.module_names();
  for (const auto& m : modules_a) {
    if (std::find(modules_b.begin(), modules_b.end(), m) == modules_b.end()) {
      throw std::invalid_argument("checkpoints differ: module '" + m + "' is only in A (" + names + ")");
    }
  }
  for (const auto& m : modules_b) {
    if (std::find(modules_a.begin(), modules_a.end(), m) == modules_a.end()) {
      throw std::invalid_argument("checkpoints differ: module '" + m + "' is only in B (" + names + ")");
    }
  }
  CheckpointDiff diff;
  for (const auto& module : modules_a) {
    const NamedTensors ta = a.module_tensors(module);
    const NamedTensors tb = b.module_tensors(module);
    std::map<std::string, torch::Tensor> by_name;
    for (const auto& [key, t] : tb) by_name[key] = t;
    for (const auto& [key, t] : ta) {
      const std::string name = module + "/" + key;
      auto it = by_name.find(key);
      if (it == by_name.end()) {
        throw std::invalid_argument("checkpoints differ: tensor '" + name + "' is only in A (" + names + ")");
      }
      if (!it->second.sizes().equals(t.sizes())) {
        throw std::invalid_argument("checkpoints differ: tensor '" + name + "' has shape " + shape_string(t) +
                                    " in A, " + shape_string(it->second) + " in B (" + names + ")");
      }
      Entry entry{name, shape_string(t), 0.0};
      if (t.numel() > 0) {
        entry.max_abs = (t.to(torch::kFloat64) - it->second.to(torch::kFloat64)).abs().max().item<double>();
      }
      diff.max_abs = std::max(diff.max_abs, entry.max_abs);
      diff.tensors.push_back(entry);
      by_name.erase(it);
    }
    if (!by_name.empty()) {
      throw std::invalid_argument("checkpoints differ: tensor '" + module + "/" + by_name.begin()->first +
                                  "' is only in B (" + names + ")");
    }
  }
  return diff;
}

}  // namespace chimera::checkpoints
