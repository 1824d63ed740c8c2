#pragma once
// What a training loop hands to Checkpointer::save (every rank, same step).
#include <torch/torch.h>

#include <map>
#include <string>
#include <utility>
#include <vector>

namespace chimera::checkpoints {

struct SaveRequest {
  int64_t step = 0;
  int64_t epoch = 0;
  std::string config;  // the resolved config as YAML (config::to_yaml), stored verbatim

  // --- Written by rank 0 only (ignored on the other ranks; may be left empty there).
  // Names become file names: [A-Za-z0-9_-]+ ("teacher", "student").
  std::vector<std::pair<std::string, const torch::nn::Module*>> modules;
  std::vector<std::pair<std::string, const torch::optim::Optimizer*>> optimizers;
  std::map<std::string, torch::Tensor> tensors;  // global named tensors, e.g. "scheduler"
  std::map<std::string, std::string> blobs;      // global named bytes, e.g. "teacher_cache_cursor"

  // --- Written by every rank into its own rank-<r>.pt, next to its RNG state
  // (captured automatically at the call).
  std::map<std::string, torch::Tensor> rank_tensors;
  std::map<std::string, std::string> rank_blobs;  // e.g. "sampler" position
};

}  // namespace chimera::checkpoints
