#pragma once
// `chimera cache verify PATH`: checks a teacher-target cache against its
// manifest — every shard present, of the recorded size and sha256, readable,
// with targets of the recorded dtype and shape, row and episode counts as
// recorded, an index sorted and without repeats that holds exactly the plan's
// ends of every episode, the shards' episodes covering the data set once, and
// every target finite. Each problem is one line naming the file.
#include <filesystem>
#include <string>
#include <vector>

namespace chimera::trainer::cache {

struct VerifyReport {
  std::vector<std::string> problems;  // empty = valid
  std::vector<std::string> notes;     // harmless oddities (stray files, a leftover build folder)
  int64_t shards = 0, targets = 0, episodes = 0, bytes = 0;
  bool ok() const { return problems.empty(); }
};

VerifyReport verify_cache(const std::filesystem::path& dir);

// What distillation runs before reading a cache: verify_cache once per content — DIR/.verified
// (data/verified_stamp.h) records the manifest's and shards' sizes and modification times after a
// clean verification, and a cache that still has them is not read again. Throws CacheError naming
// the first problem (and how many more `chimera cache verify` lists).
void require_verified_cache(const std::filesystem::path& dir);
inline constexpr const char* kVerifiedStampFile = ".verified";  // DIR/.verified

}  // namespace chimera::trainer::cache
