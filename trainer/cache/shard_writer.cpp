#include "trainer/cache/shard_writer.h"

#include <fcntl.h>
#include <unistd.h>

#include <torch/torch.h>

#include <vector>

#include "checkpoints/durable_file.h"
#include "trainer/cache/cache_error.h"
#include "trainer/cache/shard_format.h"

namespace chimera::trainer::cache {
namespace {

void fsync_file(const std::filesystem::path& path) {
  const int fd = ::open(path.c_str(), O_RDONLY);
  if (fd < 0 || ::fsync(fd) != 0) {
    if (fd >= 0) ::close(fd);
    throw std::runtime_error(path.string() + ": fsync failed");
  }
  ::close(fd);
}

data::Hid create(hid_t file, const char* name, hid_t type, const std::vector<hsize_t>& dims,
                 const std::vector<hsize_t>& chunk, int64_t compression, const std::string& where) {
  data::Hid space(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr));
  data::Hid dcpl(H5Pcreate(H5P_DATASET_CREATE));
  H5Pset_obj_track_times(dcpl.get(), 0);
  H5Pset_fill_time(dcpl.get(), H5D_FILL_TIME_NEVER);
  // Space for every dataset at creation, in creation order: the file layout then
  // does not depend on how the rows are split over append() calls.
  H5Pset_alloc_time(dcpl.get(), H5D_ALLOC_TIME_EARLY);
  if (!chunk.empty() && dims[0] > 0) {
    H5Pset_chunk(dcpl.get(), static_cast<int>(chunk.size()), chunk.data());
    if (compression > 0) {
      H5Pset_shuffle(dcpl.get());
      H5Pset_deflate(dcpl.get(), static_cast<unsigned>(compression));
    }
  }
  data::Hid ds(H5Dcreate2(file, name, type, space.get(), H5P_DEFAULT, dcpl.get(), H5P_DEFAULT));
  if (!ds.valid()) throw std::runtime_error(where + ": cannot create dataset " + name);
  return ds;
}

}  // namespace

ShardWriter::ShardWriter(std::filesystem::path path, int64_t rows, int64_t episodes, int64_t slots, int64_t dim,
                         TargetDtype dtype, int64_t compression,
                         const std::map<std::string, std::string>& string_attrs,
                         const std::map<std::string, int64_t>& int_attrs)
    : path_(std::move(path)), rows_(rows), episodes_(episodes), slots_(slots), dim_(dim), dtype_(dtype) {
  const std::string where = temp_path().string();
  std::lock_guard<std::mutex> lock(data::hdf5_mutex());
  data::hdf5_quiet();
  data::Hid fapl(H5Pcreate(H5P_FILE_ACCESS));
  H5Pset_fclose_degree(fapl.get(), H5F_CLOSE_STRONG);
  file_ = data::Hid(H5Fcreate(where.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, fapl.get()));
  if (!file_.valid()) throw std::runtime_error(where + ": cannot create HDF5 file");
  const auto R = static_cast<hsize_t>(rows), N = static_cast<hsize_t>(episodes);
  const auto S = static_cast<hsize_t>(slots), E = static_cast<hsize_t>(dim);
  const data::Hid type = target_h5_type(dtype);
  {
    const data::Hid targets = create(file_.get(), kTargetsDataset, type.get(), {R, S, E}, {1, S, E}, compression, where);
    data::write_attr_string(targets.get(), kDtypeAttribute, dtype_name(dtype), where);
  }
  create(file_.get(), kIndexDataset, H5T_STD_I64LE, {R, 2}, {}, 0, where);
  create(file_.get(), kEpisodesDataset, H5T_STD_I64LE, {N, 2}, {}, 0, where);
  for (const auto& [key, value] : string_attrs) data::write_attr_string(file_.get(), key, value, where);
  for (const auto& [key, value] : int_attrs) data::write_attr_int(file_.get(), key, value, where);
}

ShardWriter::~ShardWriter() {
  if (finished_) return;
  {
    std::lock_guard<std::mutex> lock(data::hdf5_mutex());
    file_.reset();
  }
  std::error_code ec;
  std::filesystem::remove(temp_path(), ec);
}

std::filesystem::path ShardWriter::temp_path() const { return path_.string() + ".tmp"; }

void ShardWriter::write_block(const char* name, hid_t mem_type, int64_t offset, int64_t count, const void* data) {
  if (count == 0) return;
  data::Hid ds(H5Dopen2(file_.get(), name, H5P_DEFAULT));
  data::Hid fspace(H5Dget_space(ds.get()));
  const int rank = H5Sget_simple_extent_ndims(fspace.get());
  std::vector<hsize_t> dims(rank), start(rank, 0);
  H5Sget_simple_extent_dims(fspace.get(), dims.data(), nullptr);
  start[0] = static_cast<hsize_t>(offset);
  dims[0] = static_cast<hsize_t>(count);
  H5Sselect_hyperslab(fspace.get(), H5S_SELECT_SET, start.data(), nullptr, dims.data(), nullptr);
  data::Hid mspace(H5Screate_simple(rank, dims.data(), nullptr));
  if (H5Dwrite(ds.get(), mem_type, mspace.get(), fspace.get(), H5P_DEFAULT, data) < 0) {
    throw std::runtime_error(temp_path().string() + ": writing " + name + " failed");
  }
}

void ShardWriter::append(const TargetRows& rows) {
  const torch::Tensor t = rows.targets.contiguous();
  TORCH_CHECK(t.scalar_type() == torch_dtype(dtype_) && t.dim() == 3 && t.size(0) == rows.rows() &&
                  t.size(1) == slots_ && t.size(2) == dim_,
              "ShardWriter: rows of another dtype or shape");
  if (rows_done_ + rows.rows() > rows_ || episodes_done_ + rows.num_episodes() > episodes_) {
    throw std::runtime_error(path_.string() + ": more rows than announced");
  }
  std::lock_guard<std::mutex> lock(data::hdf5_mutex());
  data::hdf5_quiet();
  const data::Hid type = target_h5_type(dtype_);
  write_block(kTargetsDataset, type.get(), rows_done_, rows.rows(), t.data_ptr());
  write_block(kIndexDataset, H5T_NATIVE_INT64, rows_done_, rows.rows(), rows.index.data());
  write_block(kEpisodesDataset, H5T_NATIVE_INT64, episodes_done_, rows.num_episodes(), rows.episodes.data());
  rows_done_ += rows.rows();
  episodes_done_ += rows.num_episodes();
}

void ShardWriter::finish() {
  if (rows_done_ != rows_ || episodes_done_ != episodes_) {
    throw std::runtime_error(path_.string() + ": " + std::to_string(rows_done_) + " of " + std::to_string(rows_) +
                             " rows written");
  }
  {
    std::lock_guard<std::mutex> lock(data::hdf5_mutex());
    if (H5Fflush(file_.get(), H5F_SCOPE_GLOBAL) < 0) throw std::runtime_error(temp_path().string() + ": flush failed");
    file_.reset();
  }
  fsync_file(temp_path());
  std::filesystem::rename(temp_path(), path_);
  checkpoints::durable::sync_dir(path_.parent_path().empty() ? "." : path_.parent_path());
  finished_ = true;
}

}  // namespace chimera::trainer::cache
