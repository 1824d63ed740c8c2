#pragma once
// The cache manifest (<cache>/manifest.yaml, trainer/cache/FORMAT.md): what
// produced the targets (teacher checkpoint sha256, data set sha256, segment
// plan), how they are stored (dtype, shape, compression), the shards with their
// counts, sizes and sha256, the creation time and the resolved config.
// A cache is complete exactly when its manifest exists (written last, atomically).
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "trainer/cache/target_dtype.h"
#include "data/segment_plan.h"

namespace chimera::trainer::cache {

inline constexpr const char* kManifestFile = "manifest.yaml";
inline constexpr const char* kFormatName = "chimera-teacher-cache";
// 2: segment ends as equal as the stride allows, T any multiple of it (data/segment_plan.h).
inline constexpr int64_t kFormatVersion = 2;

struct PlanRecord {
  int64_t segments = 0, stride = 0, min_len = 0, max_len = 0;
  static PlanRecord of(const data::SegmentPlan& plan);
  data::SegmentPlan plan() const { return data::SegmentPlan(min_len, max_len, segments, stride); }
  std::string describe() const { return plan().describe(); }
  bool operator==(const PlanRecord& o) const {
    return segments == o.segments && stride == o.stride && min_len == o.min_len && max_len == o.max_len;
  }
};

// Everything the targets depend on.
struct CacheIdentity {
  std::string teacher_checkpoint;  // where it was read from (informational)
  std::string teacher_sha256;      // sha256 of the checkpoint's model-teacher.pt
  int64_t teacher_step = 0;
  std::string data_path;           // informational
  std::string data_sha256;         // see data_set_sha256()
  int64_t episodes = 0;
  PlanRecord plan;
  TargetDtype dtype = TargetDtype::kFloat32;
  int64_t slots = 0, dim = 0;      // target shape (S, E)
};

struct ShardEntry {
  std::string file;  // relative to the cache folder
  int64_t rank = 0;
  int64_t episodes = 0;
  int64_t targets = 0;
  int64_t bytes = 0;
  std::string sha256;
};

struct CacheManifest {
  CacheIdentity identity;
  int64_t compression = 0;
  int64_t world_size = 1;
  int64_t total_targets = 0;
  std::vector<ShardEntry> shards;
  std::string created;  // UTC, ISO 8601
  std::string chimera_version;
  std::string config;   // resolved YAML

  std::string to_yaml() const;
  // Throws CacheError naming `source` and the key.
  static CacheManifest parse(const std::string& yaml_text, const std::string& source);
  // <dir>/manifest.yaml; CacheError when missing ("not a teacher-target cache") or malformed.
  static CacheManifest read(const std::filesystem::path& dir);
};

// What differs between a cache and what a caller needs, one phrase each
// ("teacher checkpoint: sha256 ab12… in the cache, cd34… in runs/t"). `plan` and
// `dtype` say whether those count.
std::vector<std::string> identity_differences(const CacheIdentity& cache, const CacheIdentity& wanted, bool plan,
                                              bool dtype);

// "shard-00001-of-00004.h5"
std::string shard_file_name(int64_t rank, int64_t world_size);
// Current UTC time, ISO 8601.
std::string utc_now();

}  // namespace chimera::trainer::cache
