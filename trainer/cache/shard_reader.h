#pragma once
// Reads one cache shard (HDF5): its index, episodes and any rows of targets.
// Thread-safe: every HDF5 call holds data::hdf5_mutex() (the episode loaders
// hold it too), so the prefetch thread may read while the loaders read frames.
#include <torch/types.h>

#include <filesystem>
#include <string>
#include <vector>

#include "data/hdf5_util.h"
#include "trainer/cache/target_dtype.h"

namespace chimera::trainer::cache {

class ShardReader {
 public:
  // Opens and checks the structure: datasets present, targets (R, slots, dim) of
  // `dtype`, index (R, 2), episodes (N, 2). Throws CacheError naming the file and dataset.
  ShardReader(std::filesystem::path path, TargetDtype dtype, int64_t slots, int64_t dim);
  ~ShardReader();
  ShardReader(const ShardReader&) = delete;
  ShardReader& operator=(const ShardReader&) = delete;

  const std::filesystem::path& path() const { return path_; }
  int64_t rows() const { return rows_; }
  const std::vector<int64_t>& index() const { return index_; }        // 2 per row: episode, end
  const std::vector<int64_t>& episodes() const { return episodes_; }  // 2 per episode: id, length
  // Rows (any order, repeats allowed) -> (n, S, E) in the storage dtype.
  torch::Tensor read_rows(const std::vector<int64_t>& rows);
  int64_t row_bytes() const { return slots_ * dim_ * dtype_bytes(dtype_); }

 private:
  std::filesystem::path path_;
  TargetDtype dtype_;
  int64_t slots_, dim_, rows_ = 0;
  std::vector<int64_t> index_, episodes_;
  data::Hid file_, targets_;
};

}  // namespace chimera::trainer::cache
