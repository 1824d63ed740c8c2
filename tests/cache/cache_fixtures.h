#pragma once
// Shared fixtures of the cache tests: temp folders and small caches of
// deterministic targets written with the real shard writer and manifest.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "checkpoints/durable_file.h"
#include "common/sha256.h"
#include "data/segment_plan.h"
#include "trainer/cache/cache_manifest.h"
#include "trainer/cache/shard_writer.h"

namespace chimera::trainer::cache::testing {

namespace fs = std::filesystem;

class TempDir {
 public:
  TempDir() {
    char pattern[] = "/tmp/chimera-cache-test-XXXXXX";
    path_ = ::mkdtemp(pattern);
  }
  ~TempDir() {
    std::error_code ec;
    checkpoints::durable::remove_tree(path_, ec);
  }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

// The target of (episode, end): a deterministic pattern, exactly representable in float16.
inline torch::Tensor pattern_target(int64_t episode, int64_t end, int64_t slots, int64_t dim) {
  return (torch::arange(slots * dim, torch::kFloat32).view({slots, dim}) % 17 - 8) * 0.25 + episode +
         0.5 * static_cast<double>(end);
}

struct FakeCache {
  int64_t episodes = 6;
  std::vector<int64_t> lengths;  // per episode (default: 24 each)
  data::SegmentPlan plan{8, 24, 4, 2};
  TargetDtype dtype = TargetDtype::kFloat32;
  int64_t slots = 4, dim = 8;
  int64_t world = 2;
  int64_t compression = 0;

  int64_t length(int64_t e) const { return lengths.empty() ? 24 : lengths[e]; }
  CacheIdentity identity() const {
    CacheIdentity id;
    id.teacher_checkpoint = "runs/teacher/checkpoints/step-000004";
    id.teacher_sha256 = std::string(64, 'a');
    id.teacher_step = 4;
    id.data_path = "datasets/tiny/train.h5";
    id.data_sha256 = std::string(64, 'b');
    id.episodes = episodes;
    id.plan = PlanRecord::of(plan);
    id.dtype = dtype;
    id.slots = slots;
    id.dim = dim;
    return id;
  }
  // Writes shards (rank r: episodes r, r+W, ...) and the manifest into `dir`.
  CacheManifest write(const fs::path& dir) const {
    fs::create_directories(dir);
    CacheManifest m;
    m.identity = identity();
    m.compression = compression;
    m.world_size = world;
    m.created = utc_now();
    m.chimera_version = "test";
    for (int64_t r = 0; r < world; ++r) {
      TargetRows rows;
      std::vector<torch::Tensor> parts;
      for (int64_t e = r; e < episodes; e += world) {
        rows.episodes.push_back(e);
        rows.episodes.push_back(length(e));
        for (int64_t end : plan.ends_for_length(length(e))) {
          rows.index.push_back(e);
          rows.index.push_back(end);
          parts.push_back(pattern_target(e, end, slots, dim).unsqueeze(0));
        }
      }
      rows.targets = encode_targets(parts.empty() ? torch::empty({0, slots, dim}) : torch::cat(parts), dtype, "test");
      const std::string name = shard_file_name(r, world);
      ShardWriter writer(dir / name, rows.rows(), rows.num_episodes(), slots, dim, dtype, compression, {}, {});
      writer.append(rows);
      writer.finish();
      m.shards.push_back({name, r, rows.num_episodes(), rows.rows(), static_cast<int64_t>(fs::file_size(dir / name)),
                          common::Sha256::of_file(dir / name)});
      m.total_targets += rows.rows();
    }
    checkpoints::durable::replace_file(dir / kManifestFile, m.to_yaml());
    return m;
  }
};

inline std::string read_bytes(const fs::path& path) { return checkpoints::durable::read_file(path); }

inline void write_bytes(const fs::path& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << bytes;
}

}  // namespace chimera::trainer::cache::testing
