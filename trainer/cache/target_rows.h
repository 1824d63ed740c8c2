#pragma once
// Targets of some episodes, in storage form, as the builder produces them and
// the shard writer stores them: rows sorted by (episode, end).
#include <torch/types.h>

#include <cstdint>
#include <vector>

namespace chimera::trainer::cache {

struct TargetRows {
  std::vector<int64_t> index;     // 2 per row: episode id, end step (frames observed)
  std::vector<int64_t> episodes;  // 2 per episode: episode id, episode length
  torch::Tensor targets;          // (rows, S, E) in the storage dtype, contiguous CPU

  int64_t rows() const { return static_cast<int64_t>(index.size() / 2); }
  int64_t num_episodes() const { return static_cast<int64_t>(episodes.size() / 2); }
};

}  // namespace chimera::trainer::cache
