#pragma once
// `chimera checkpoint diff A B`: max |a - b| over every stored module tensor.
#include <string>
#include <vector>

#include "checkpoints/checkpoint.h"

namespace chimera::checkpoints {

struct CheckpointDiff {
  struct Entry {
    std::string name;  // "<module>/<dotted path>"
    std::string shape;
    double max_abs = 0.0;
  };
  std::vector<Entry> tensors;
  double max_abs = 0.0;

  // Refuses (std::invalid_argument) checkpoints whose modules, tensor names,
  // shapes differ, naming the first offending tensor.
  static CheckpointDiff compute(const Checkpoint& a, const Checkpoint& b);
};

}  // namespace chimera::checkpoints
