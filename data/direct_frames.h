#pragma once
// Image reads that bypass HDF5: an uncompressed image dataset (N, R, S, S, 3) uint8 is stored
// contiguously (`chimera simulate` with data.compression = 0, the default; episode_writer.h), so
// image (e, r) sits at a fixed offset in the file and the loader threads pread() the bytes
// straight into their batches, in parallel. Through HDF5 every read holds the process-wide
// hdf5_mutex() (data/hdf5_util.h), which serialises the loader's workers (`chimera bench loader`).
// The files are immutable once written (episode_writer.h), so the offset stays valid. Other
// layouts (gzip'd, chunked: older files) are read through HDF5 as before.
//
//   auto direct = DirectFrames::probe(file, ds, path, "frames/rgb");   // HDF5 lock held
//   direct->read(e, rows, out);                                        // no lock
#include <hdf5.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace chimera::data {

class DirectFrames {
 public:
  // With the HDF5 lock held: a reader for `ds` (N, R, S, S, 3) uint8 in `file` (at `path`), or
  // null when it is not stored contiguously and uncompressed at a known offset.
  static std::unique_ptr<DirectFrames> probe(hid_t file, hid_t ds, const std::string& path, const std::string& name);
  ~DirectFrames();
  DirectFrames(const DirectFrames&) = delete;
  DirectFrames& operator=(const DirectFrames&) = delete;

  // Without the lock: images `rows` of episode e into `out`, S * S * 3 bytes each (the caller
  // has checked the indices). Consecutive rows are one read. Throws DataError naming the file
  // and dataset on a failed or short read (a truncated file).
  void read(int64_t e, const std::vector<int64_t>& rows, uint8_t* out) const;
  // Images [start, start + count) of episode e in one read; as read() otherwise.
  void read_range(int64_t e, int64_t start, int64_t count, uint8_t* out) const;

 private:
  DirectFrames(int fd, std::string path, std::string name, int64_t base, int64_t rows_per_episode,
               int64_t image_bytes);

  int fd_;
  std::string path_, name_;
  int64_t base_;              // file offset of image (0, 0)
  int64_t rows_per_episode_;  // R
  int64_t image_bytes_;       // S * S * 3
};

}  // namespace chimera::data
