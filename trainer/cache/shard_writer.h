#pragma once
// Writes one cache shard (HDF5) from committed chunks, streaming:
//   ShardWriter w(final_path, rows, episodes, S, E, dtype, compression, attrs);
//   w.append(chunk_rows); ...          // in order
//   w.finish();                        // close, fsync, rename over final_path, fsync folder
// Until finish() the data lives in "<final_path>.tmp" (removed by the destructor
// if finish() never ran), so a shard at its final name is always complete.
// Output is deterministic: object timestamps are off, so the same rows give the
// same bytes.
#include <filesystem>
#include <map>
#include <string>

#include "data/hdf5_util.h"
#include "trainer/cache/target_dtype.h"
#include "trainer/cache/target_rows.h"

namespace chimera::trainer::cache {

class ShardWriter {
 public:
  ShardWriter(std::filesystem::path path, int64_t rows, int64_t episodes, int64_t slots, int64_t dim,
              TargetDtype dtype, int64_t compression, const std::map<std::string, std::string>& string_attrs,
              const std::map<std::string, int64_t>& int_attrs);
  ~ShardWriter();
  ShardWriter(const ShardWriter&) = delete;
  ShardWriter& operator=(const ShardWriter&) = delete;

  void append(const TargetRows& rows);
  void finish();
  std::filesystem::path temp_path() const;

 private:
  void write_block(const char* name, hid_t mem_type, int64_t offset, int64_t count, const void* data);

  std::filesystem::path path_;
  int64_t rows_, episodes_, slots_, dim_;
  TargetDtype dtype_;
  int64_t rows_done_ = 0, episodes_done_ = 0;
  bool finished_ = false;
  data::Hid file_;
};

}  // namespace chimera::trainer::cache
