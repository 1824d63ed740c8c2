#pragma once
// The unit of commit of `chimera build-cache`: the targets of a group of
// `cache.commit_episodes` consecutive episodes of one rank, in one file
//   <cache>/.build/rank-RRRRR/chunk-CCCCCC.bin
// written atomically (temp + fsync + rename + fsync of the folder), so after a
// crash every chunk file present is complete. A trailing sha256 of the body
// also catches a file damaged later (it is then recomputed). Layout
// (little endian): "CHMCHNK1", int64 rows, episodes, S, E, dtype code,
// index (2·rows int64), episodes (2·episodes int64), targets (rows·S·E
// elements of the dtype), then the 64 hex digits of the sha256 of everything before.
#include <filesystem>
#include <optional>
#include <string>

#include "trainer/cache/target_dtype.h"
#include "trainer/cache/target_rows.h"

namespace chimera::trainer::cache {

std::filesystem::path chunk_path(const std::filesystem::path& rank_dir, int64_t chunk);

void write_chunk(const std::filesystem::path& path, const TargetRows& rows, TargetDtype dtype);

// The chunk, or nothing when the file is missing, incomplete or damaged
// (`problem` says which); throws CacheError when it is intact but of another
// dtype or shape than expected.
std::optional<TargetRows> read_chunk(const std::filesystem::path& path, TargetDtype dtype, int64_t slots,
                                     int64_t dim, std::string* problem = nullptr);

}  // namespace chimera::trainer::cache
