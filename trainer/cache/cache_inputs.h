#pragma once
// The identities of a cache's inputs, computed the same way by the builder and
// the distiller:
//   teacher: the sha256 of model-teacher.pt recorded in the teacher checkpoint's
//            (itself checksummed) manifest, so the weights decide, not the path;
//   data:    the episode files' `data_sha256` (data/SCHEMA.md, sha256 of every
//            dataset's raw bytes); a split of several shards hashes the lines
//            "<file name>:<data_sha256>\n" in shard order; a file without a
//            manifest attribute (a foreign export) contributes the sha256 of its bytes.
#include <string>

#include "data/episode_dataset.h"
#include "trainer/cache/cache_manifest.h"
#include "trainer/config/config.h"

namespace chimera::trainer::cache {

struct TeacherIdentity {
  std::string checkpoint;  // the resolved checkpoint folder
  std::string sha256;
  int64_t step = 0;
};

// `path`: a checkpoint folder or a run folder (its latest valid checkpoint).
// Throws std::invalid_argument naming it when there is none or it has no teacher.
TeacherIdentity teacher_identity(const std::string& path);

std::string data_set_sha256(data::EpisodeDataset& dataset);

// What a cache for `config` must record: teacher (distill.teacher_checkpoint),
// data (data.train), the segment plan (distill.* + cache.stride), cache.dtype,
// the shape (model.student.slots, model.student.dim).
CacheIdentity wanted_identity(const config::Config& config, data::EpisodeDataset& dataset,
                              const TeacherIdentity& teacher);

}  // namespace chimera::trainer::cache
