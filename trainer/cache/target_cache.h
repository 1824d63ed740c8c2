#pragma once
// A built teacher-target cache opened for reading: the manifest, every shard
// and one index (episode id, end step) -> (shard, row) over all of them.
//
//   TargetCache cache("runs/cache");        // manifest + shard structure checked
//   auto t = cache.read({3, 7}, {6, 12, 18, 24});   // (N=4, B=2, S, E) float32
//
// A missing (episode, end) throws CacheError naming both (never a substitute).
// Opening checks every shard's size against the manifest (a truncated or
// missing shard is refused at once); `chimera cache verify` also checks the sha256.
#include <torch/types.h>

#include <atomic>
#include <filesystem>
#include <memory>
#include <optional>
#include <unordered_map>
#include <vector>

#include "trainer/cache/cache_manifest.h"
#include "trainer/cache/shard_reader.h"

namespace chimera::trainer::cache {

struct CacheReadStats {
  int64_t hits = 0;
  int64_t misses = 0;
  int64_t bytes = 0;        // target bytes read (storage dtype, before decompression)
  double read_seconds = 0;  // time spent in read()
};

class TargetCache {
 public:
  explicit TargetCache(std::filesystem::path dir);

  const std::filesystem::path& dir() const { return dir_; }
  const CacheManifest& manifest() const { return manifest_; }
  struct Location {
    int32_t shard;
    int64_t row;
  };
  std::optional<Location> find(int64_t episode, int64_t end) const;
  // The cached ends of an episode (ascending); empty for an unknown episode.
  std::vector<int64_t> ends_of(int64_t episode) const;
  // Episode length recorded by the builder (-1 when the episode is not cached).
  int64_t episode_length(int64_t episode) const;
  int64_t num_episodes() const { return static_cast<int64_t>(lengths_.size()); }

  // ends (N) x episodes (B) -> (N, B, S, E) float32 (CPU). Thread-safe. pinned: the result
  // lies in page-locked memory (needs CUDA), so its copy to the GPU is asynchronous.
  torch::Tensor read(const std::vector<int64_t>& episodes, const std::vector<int64_t>& ends, bool pinned = false);
  CacheReadStats stats() const;

 private:
  static uint64_t key(int64_t episode, int64_t end) {
    return (static_cast<uint64_t>(episode) << 24) ^ static_cast<uint64_t>(end);
  }
  std::filesystem::path dir_;
  CacheManifest manifest_;
  std::vector<std::unique_ptr<ShardReader>> shards_;
  std::unordered_map<uint64_t, Location> index_;
  std::unordered_map<int64_t, int64_t> lengths_;
  std::unordered_map<int64_t, std::vector<int64_t>> ends_;
  std::atomic<int64_t> hits_{0}, misses_{0}, bytes_{0};
  std::atomic<int64_t> read_ns_{0};
};

}  // namespace chimera::trainer::cache
