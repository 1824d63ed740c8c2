#pragma once
// Reads one HDF5 episode file (data/SCHEMA.md), lazily and validated.
//
// The file is opened and validated on first use (not in the constructor), so a
// reader can be built before fork and used after. Every read holds hdf5_mutex()
// (see hdf5_util.h): one EpisodeFile may be shared by all loader threads. Image
// datasets get a chunk cache of `chunk_cache_mb` (per dataset).
//
// Validation (any failure throws DataError "<path>: <dataset>: <what>"): file
// missing, not HDF5, unreadable/truncated, unknown schema_version, missing
// attribute or dataset, wrong dtype or shape, episodes/length outside [1, T],
// alt/first_seen outside [0, length) (checked per episode on read).
#include <torch/torch.h>

#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "data/hdf5_util.h"

namespace chimera::data {

struct EpisodeFileInfo {
  std::string path, split, simulator;
  int64_t schema_version = 0;
  int64_t episodes = 0;         // N
  int64_t length = 0;           // T (array length)
  int64_t alt_per_episode = 0;  // A
  int64_t image_size = 0;       // S
  double forward_m = 0, turn_deg = 0;
  double alt_radius_m = 1.0;    // optional attribute (default 1.0 for foreign exports)
  std::vector<int32_t> lengths;       // episodes/length
  std::vector<int64_t> scene_seeds;   // episodes/scene_seed
};

class DirectFrames;

class EpisodeFile {
 public:
  explicit EpisodeFile(std::string path, int64_t chunk_cache_mb = 64);
  ~EpisodeFile();
  EpisodeFile(const EpisodeFile&) = delete;
  EpisodeFile& operator=(const EpisodeFile&) = delete;

  const std::string& path() const { return path_; }
  // Opens and validates on first call.
  const EpisodeFileInfo& info();
  int64_t num_episodes() { return info().episodes; }
  int64_t episode_length(int64_t e) { return info().lengths.at(check_episode(e)); }

  // Frames [start, start + count) of episode e.            -> (count, S, S, 3) uint8
  torch::Tensor read_rgb(int64_t e, int64_t start, int64_t count);
  // The same frames into `out` (count, S, S, 3) uint8 contiguous, e.g. a slice of a batch in
  // pinned memory (no intermediate tensor, no later copy).
  void read_rgb_into(int64_t e, int64_t start, int64_t count, const torch::Tensor& out);
  // Frames at the given steps of episode e.                -> (n, S, S, 3) uint8
  torch::Tensor read_rgb_at(int64_t e, const std::vector<int64_t>& steps);
  torch::Tensor read_poses(int64_t e);      // (length, 7) float32, absolute
  torch::Tensor read_odometry(int64_t e);   // (length, 7) float32
  // Alternative views of episode e.
  torch::Tensor read_alt_rgb_at(int64_t e, const std::vector<int64_t>& indices);  // (n, S, S, 3) uint8
  torch::Tensor read_alt_poses(int64_t e);       // (A, 7) float32
  torch::Tensor read_alt_first_seen(int64_t e);  // (A,) int32, validated against the length
  // Whether frames/rgb and alt/rgb are read with pread, outside HDF5 and its lock
  // (data/direct_frames.h: uncompressed files); opens the file.
  bool reads_images_directly();

 private:
  void open_locked();
  int64_t check_episode(int64_t e);
  // Throws DataError naming the file, dataset, episode and first row when `rows` holds a NaN or inf.
  void require_finite(const torch::Tensor& rows, const char* dataset, int64_t e) const;
  hid_t dataset(const char* name);
  // Reads the hyperslab [e, rows..] of a dataset whose rows have `row_shape`.
  void read_rows(const char* name, hid_t mem_type, int64_t e, const std::vector<int64_t>& rows,
                 const std::vector<hsize_t>& inner, void* out);
  void read_range(const char* name, hid_t mem_type, int64_t e, int64_t start, int64_t count,
                  const std::vector<hsize_t>& inner, void* out);
  // Images `rows` of episode e of `name` (N, R, S, S, 3) -> (rows, S, S, 3) uint8, with `direct`
  // when it exists (`lock`, the held HDF5 lock, released first), else through HDF5.
  torch::Tensor read_image_rows(std::unique_lock<std::mutex>& lock, const DirectFrames* direct, const char* name,
                                int64_t e, const std::vector<int64_t>& rows);

  std::string path_;
  int64_t chunk_cache_mb_;
  bool opened_ = false;
  EpisodeFileInfo info_;
  Hid file_;
  std::map<std::string, Hid> datasets_;
  std::unique_ptr<DirectFrames> direct_rgb_, direct_alt_;  // null: read through HDF5
};

}  // namespace chimera::data
