#pragma once
// All episodes of a split: one HDF5 file or a directory of shards (every *.h5 in
// it, sorted by name), indexed globally 0..N−1 in shard order. Files are opened
// lazily (on the first call that needs them); all shards must agree on
// image_size.
#include <torch/torch.h>

#include <memory>
#include <string>
#include <vector>

#include "data/episode_file.h"

namespace chimera::data {

class EpisodeDataset {
 public:
  explicit EpisodeDataset(const std::string& path, int64_t chunk_cache_mb = 64);

  int64_t num_episodes();
  int64_t image_size();
  int64_t episode_length(int64_t episode);
  double alt_radius_m();
  const std::vector<std::string>& files() const { return paths_; }
  // The shard holding a global episode index, and the index inside it.
  EpisodeFile& file_of(int64_t episode, int64_t& local);

 private:
  void index();
  std::vector<std::string> paths_;
  std::vector<std::unique_ptr<EpisodeFile>> files_;
  std::vector<int64_t> offsets_;  // first global index of each shard, + total
  bool indexed_ = false;
  std::mutex mutex_;
};

}  // namespace chimera::data
