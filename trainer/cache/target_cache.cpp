#include "trainer/cache/target_cache.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <map>

#include "trainer/cache/cache_error.h"

namespace chimera::trainer::cache {

TargetCache::TargetCache(std::filesystem::path dir) : dir_(std::move(dir)), manifest_(CacheManifest::read(dir_)) {
  const CacheIdentity& id = manifest_.identity;
  for (size_t s = 0; s < manifest_.shards.size(); ++s) {
    const ShardEntry& entry = manifest_.shards[s];
    const auto path = dir_ / entry.file;
    std::error_code ec;
    const auto size = std::filesystem::file_size(path, ec);
    if (ec) throw CacheError(path.string() + ": shard listed in the manifest is missing");
    if (static_cast<int64_t>(size) != entry.bytes) {
      throw CacheError(path.string() + ": " + std::to_string(size) + " bytes, the manifest says " +
                       std::to_string(entry.bytes) + " (truncated or replaced; run `chimera cache verify`)");
    }
    auto reader = std::make_unique<ShardReader>(path, id.dtype, id.slots, id.dim);
    if (reader->rows() != entry.targets) {
      throw CacheError(path.string() + ": " + std::to_string(reader->rows()) + " targets, the manifest says " +
                       std::to_string(entry.targets));
    }
    const auto& idx = reader->index();
    for (int64_t r = 0; r < reader->rows(); ++r) {
      const int64_t episode = idx[2 * r], end = idx[2 * r + 1];
      if (!index_.emplace(key(episode, end), Location{static_cast<int32_t>(s), r}).second) {
        throw CacheError(path.string() + ": episode " + std::to_string(episode) + " end " + std::to_string(end) +
                         " is stored twice");
      }
      ends_[episode].push_back(end);
    }
    const auto& eps = reader->episodes();
    for (size_t e = 0; e + 1 < eps.size(); e += 2) lengths_[eps[e]] = eps[e + 1];
    shards_.push_back(std::move(reader));
  }
  for (auto& [episode, ends] : ends_) std::sort(ends.begin(), ends.end());
}

std::optional<TargetCache::Location> TargetCache::find(int64_t episode, int64_t end) const {
  const auto it = index_.find(key(episode, end));
  if (it == index_.end()) return std::nullopt;
  return it->second;
}

std::vector<int64_t> TargetCache::ends_of(int64_t episode) const {
  const auto it = ends_.find(episode);
  return it == ends_.end() ? std::vector<int64_t>{} : it->second;
}

int64_t TargetCache::episode_length(int64_t episode) const {
  const auto it = lengths_.find(episode);
  return it == lengths_.end() ? -1 : it->second;
}

torch::Tensor TargetCache::read(const std::vector<int64_t>& episodes, const std::vector<int64_t>& ends,
                                bool pinned) {
  const auto start = std::chrono::steady_clock::now();
  const auto B = static_cast<int64_t>(episodes.size()), N = static_cast<int64_t>(ends.size());
  const CacheIdentity& id = manifest_.identity;
  // Group the wanted rows by shard: one read per shard.
  std::map<int32_t, std::vector<std::pair<int64_t, int64_t>>> wanted;  // shard -> (slot n*B+b, row)
  for (int64_t n = 0; n < N; ++n) {
    for (int64_t b = 0; b < B; ++b) {
      const auto location = find(episodes[b], ends[n]);
      if (!location) {
        ++misses_;
        const int64_t length = episode_length(episodes[b]);
        throw CacheError(dir_.string() + ": no target for episode " + std::to_string(episodes[b]) + " at end " +
                         std::to_string(ends[n]) + " (cached ends of that episode: " +
                         (length < 0 ? std::string("none, the episode is not in the cache")
                                     : std::to_string(ends_of(episodes[b]).size()) + " for plan " +
                                           id.plan.describe()) +
                         "); the distiller never substitutes a missing target");
      }
      wanted[location->shard].emplace_back(n * B + b, location->row);
    }
  }
  auto out = torch::empty({N, B, id.slots, id.dim}, torch::dtype(torch::kFloat32).pinned_memory(pinned));
  auto flat = out.view({N * B, id.slots, id.dim});
  int64_t bytes = 0;
  for (const auto& [shard, slots] : wanted) {
    std::vector<int64_t> rows, positions;
    for (const auto& [position, row] : slots) {
      positions.push_back(position);
      rows.push_back(row);
    }
    const auto stored = shards_[shard]->read_rows(rows);
    flat.index_copy_(0, torch::tensor(positions, torch::kInt64), decode_targets(stored));
    bytes += static_cast<int64_t>(rows.size()) * shards_[shard]->row_bytes();
  }
  hits_ += N * B;
  bytes_ += bytes;
  read_ns_ += std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now() - start).count();
  return out;
}

CacheReadStats TargetCache::stats() const {
  CacheReadStats s;
  s.hits = hits_.load();
  s.misses = misses_.load();
  s.bytes = bytes_.load();
  s.read_seconds = 1e-9 * static_cast<double>(read_ns_.load());
  return s;
}

}  // namespace chimera::trainer::cache
