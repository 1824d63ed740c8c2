#include "data/direct_frames.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "data/hdf5_util.h"

namespace chimera::data {

std::unique_ptr<DirectFrames> DirectFrames::probe(hid_t file, hid_t ds, const std::string& path,
                                                  const std::string& name) {
  // H5Dget_offset is relative to the file's base address: only files without a user block.
  Hid fcpl(H5Fget_create_plist(file));
  hsize_t userblock = 1;
  if (!fcpl.valid() || H5Pget_userblock(fcpl.get(), &userblock) < 0 || userblock != 0) return nullptr;
  Hid dcpl(H5Dget_create_plist(ds));
  if (!dcpl.valid() || H5Pget_layout(dcpl.get()) != H5D_CONTIGUOUS) return nullptr;
  Hid type(H5Dget_type(ds));
  if (H5Tequal(type.get(), H5T_NATIVE_UINT8) <= 0) return nullptr;
  Hid space(H5Dget_space(ds));
  hsize_t dims[5] = {};
  if (H5Sget_simple_extent_ndims(space.get()) != 5) return nullptr;
  H5Sget_simple_extent_dims(space.get(), dims, nullptr);
  const haddr_t base = H5Dget_offset(ds);  // HADDR_UNDEF: no storage allocated (nothing written)
  if (base == HADDR_UNDEF) return nullptr;
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return nullptr;
  return std::unique_ptr<DirectFrames>(new DirectFrames(fd, path, name, static_cast<int64_t>(base),
                                                        static_cast<int64_t>(dims[1]),
                                                        static_cast<int64_t>(dims[2] * dims[3] * dims[4])));
}

DirectFrames::DirectFrames(int fd, std::string path, std::string name, int64_t base, int64_t rows_per_episode,
                           int64_t image_bytes)
    : fd_(fd),
      path_(std::move(path)),
      name_(std::move(name)),
      base_(base),
      rows_per_episode_(rows_per_episode),
      image_bytes_(image_bytes) {}

DirectFrames::~DirectFrames() { ::close(fd_); }

void DirectFrames::read(int64_t e, const std::vector<int64_t>& rows, uint8_t* out) const {
  size_t k = 0;
  while (k < rows.size()) {
    size_t run = 1;
    while (k + run < rows.size() && rows[k + run] == rows[k] + static_cast<int64_t>(run)) ++run;
    read_range(e, rows[k], static_cast<int64_t>(run), out + k * image_bytes_);
    k += run;
  }
}

void DirectFrames::read_range(int64_t e, int64_t start, int64_t count, uint8_t* out) const {
  const int64_t offset = base_ + (e * rows_per_episode_ + start) * image_bytes_;
  const size_t want = static_cast<size_t>(count * image_bytes_);
  size_t done = 0;
  while (done < want) {
    const ssize_t got = ::pread(fd_, out + done, want - done, static_cast<off_t>(offset + done));
    if (got < 0 && errno == EINTR) continue;
    if (got <= 0)
      throw DataError(path_ + ": " + name_ + ": read of episode " + std::to_string(e) + " failed (" +
                      (got < 0 ? std::string(std::strerror(errno)) : "end of file: truncated file?") + ")");
    done += static_cast<size_t>(got);
  }
}

}  // namespace chimera::data
