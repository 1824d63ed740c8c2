#pragma once
// Writes episodes into one HDF5 file in the schema of data/SCHEMA.md.
//
// Crash safety: everything goes to "<path>.tmp"; finish() closes the file and
// renames it to <path> (atomic on POSIX), then writes "<path>.manifest.json".
// A writer destroyed before finish() removes the temporary file, so a file at
// <path> is always complete.
// Determinism: object timestamps are off (H5Pset_obj_track_times), so the same
// episodes give a byte-identical file.
// Episodes must be written in index order 0..N−1 (the data hashes are streamed).
#include <nlohmann/json.hpp>

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "common/sha256.h"
#include "data/camera.h"
#include "data/episode.h"
#include "data/hdf5_util.h"
#include "data/odometry_error_options.h"

namespace chimera::data {

struct EpisodeFileHeader {
  std::string split = "train";
  int64_t episodes = 0;         // N
  int64_t length = 0;           // T (array length; episodes/length may be shorter)
  int64_t alt_per_episode = 0;  // A
  double forward_m = 0.10, turn_deg = 5.0;
  double alt_radius_m = 1.0, odometry_noise = 0.0;
  OdometryErrorOptions odometry_error;
  Camera camera;
  int64_t compression = 0;  // gzip level of the image datasets
  std::string simulator;    // default: schema::kSimulator
};

class EpisodeWriter {
 public:
  EpisodeWriter(std::string path, EpisodeFileHeader header);
  ~EpisodeWriter();
  EpisodeWriter(const EpisodeWriter&) = delete;
  EpisodeWriter& operator=(const EpisodeWriter&) = delete;

  void write(int64_t index, const Episode& episode);
  // Completes the file. `manifest` holds the producer's fields (seeds, config, ...); the
  // writer adds counts, schema, motion, camera, per-dataset sha256 and data_sha256. The
  // manifest is stored as the root attribute `manifest` and beside the file (+ file_sha256).
  // Returns the full manifest.
  nlohmann::json finish(nlohmann::json manifest);

  const std::string& path() const { return path_; }
  std::string temp_path() const { return path_ + ".tmp"; }

 private:
  hid_t create_dataset(const std::string& name, hid_t type, const std::vector<hsize_t>& dims,
                       const std::vector<hsize_t>& chunk, bool compress);
  void write_rows(const std::string& name, hid_t mem_type, int64_t index, const void* data, size_t row_bytes);

  std::string path_;
  EpisodeFileHeader header_;
  Hid file_;
  std::map<std::string, Hid> datasets_;
  std::map<std::string, common::Sha256> hashes_;
  std::vector<int32_t> lengths_;
  std::vector<int64_t> seeds_;
  int64_t next_ = 0;
  bool finished_ = false;
};

}  // namespace chimera::data
