#include "trainer/cache/shard_reader.h"

#include <torch/torch.h>

#include <algorithm>

#include "trainer/cache/cache_error.h"
#include "trainer/cache/shard_format.h"

namespace chimera::trainer::cache {
namespace {

std::vector<hsize_t> dims_of(hid_t ds) {
  data::Hid space(H5Dget_space(ds));
  const int rank = H5Sget_simple_extent_ndims(space.get());
  std::vector<hsize_t> dims(std::max(rank, 0));
  H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr);
  return dims;
}

std::vector<int64_t> read_pairs(hid_t file, const char* name, int64_t expected_rows, const std::string& where) {
  if (H5Lexists(file, name, H5P_DEFAULT) <= 0) throw CacheError(where + ": missing dataset '" + name + "'");
  data::Hid ds(H5Dopen2(file, name, H5P_DEFAULT));
  const auto dims = dims_of(ds.get());
  if (dims.size() != 2 || dims[1] != 2 || (expected_rows >= 0 && static_cast<int64_t>(dims[0]) != expected_rows)) {
    throw CacheError(where + ": dataset '" + name + "' has the wrong shape");
  }
  data::Hid type(H5Dget_type(ds.get()));
  if (H5Tget_class(type.get()) != H5T_INTEGER || H5Tget_size(type.get()) != 8) {
    throw CacheError(where + ": dataset '" + name + "' is not int64");
  }
  std::vector<int64_t> values(dims[0] * 2);
  if (!values.empty() && H5Dread(ds.get(), H5T_NATIVE_INT64, H5S_ALL, H5S_ALL, H5P_DEFAULT, values.data()) < 0) {
    throw CacheError(where + ": cannot read dataset '" + name + "' (truncated or corrupt)");
  }
  return values;
}

}  // namespace

ShardReader::ShardReader(std::filesystem::path path, TargetDtype dtype, int64_t slots, int64_t dim)
    : path_(std::move(path)), dtype_(dtype), slots_(slots), dim_(dim) {
  const std::string where = path_.string();
  std::lock_guard<std::mutex> lock(data::hdf5_mutex());
  data::hdf5_quiet();
  if (H5Fis_hdf5(where.c_str()) <= 0) throw CacheError(where + ": missing or not an HDF5 file");
  data::Hid fapl(H5Pcreate(H5P_FILE_ACCESS));
  H5Pset_fclose_degree(fapl.get(), H5F_CLOSE_STRONG);
  file_ = data::Hid(H5Fopen(where.c_str(), H5F_ACC_RDONLY, fapl.get()));
  if (!file_.valid()) throw CacheError(where + ": cannot open HDF5 file (truncated or corrupt)");
  if (H5Lexists(file_.get(), kTargetsDataset, H5P_DEFAULT) <= 0) {
    throw CacheError(where + ": missing dataset '" + std::string(kTargetsDataset) + "'");
  }
  targets_ = data::Hid(H5Dopen2(file_.get(), kTargetsDataset, H5P_DEFAULT));
  const auto dims = dims_of(targets_.get());
  if (dims.size() != 3 || static_cast<int64_t>(dims[1]) != slots || static_cast<int64_t>(dims[2]) != dim) {
    std::string shape;
    for (auto d : dims) shape += (shape.empty() ? "" : ", ") + std::to_string(d);
    throw CacheError(where + ": targets have shape (" + shape + "), expected (rows, " + std::to_string(slots) + ", " +
                     std::to_string(dim) + ")");
  }
  rows_ = static_cast<int64_t>(dims[0]);
  std::string stored;
  if (!data::read_attr_string(targets_.get(), kDtypeAttribute, stored, where + ": targets") ||
      stored != dtype_name(dtype)) {
    throw CacheError(where + ": targets are stored as '" + stored + "', the manifest says " + dtype_name(dtype));
  }
  data::Hid type(H5Dget_type(targets_.get()));
  const bool float_class = H5Tget_class(type.get()) == H5T_FLOAT;
  if (H5Tget_size(type.get()) != static_cast<size_t>(dtype_bytes(dtype)) ||
      float_class != (dtype != TargetDtype::kBFloat16)) {
    throw CacheError(where + ": targets' HDF5 type does not match " + dtype_name(dtype));
  }
  index_ = read_pairs(file_.get(), kIndexDataset, rows_, where);
  episodes_ = read_pairs(file_.get(), kEpisodesDataset, -1, where);
}

ShardReader::~ShardReader() {
  std::lock_guard<std::mutex> lock(data::hdf5_mutex());
  targets_.reset();
  file_.reset();
}

torch::Tensor ShardReader::read_rows(const std::vector<int64_t>& rows) {
  std::vector<int64_t> unique = rows;
  std::sort(unique.begin(), unique.end());
  unique.erase(std::unique(unique.begin(), unique.end()), unique.end());
  for (int64_t r : unique) {
    if (r < 0 || r >= rows_) throw CacheError(path_.string() + ": row " + std::to_string(r) + " out of range");
  }
  auto out = torch::empty({static_cast<int64_t>(unique.size()), slots_, dim_},
                          torch::TensorOptions().dtype(torch_dtype(dtype_)));
  if (!unique.empty()) {
    std::lock_guard<std::mutex> lock(data::hdf5_mutex());
    data::hdf5_quiet();
    data::Hid fspace(H5Dget_space(targets_.get()));
    H5Sselect_none(fspace.get());
    // Runs of consecutive rows become one hyperslab each.
    for (size_t i = 0; i < unique.size();) {
      size_t j = i + 1;
      while (j < unique.size() && unique[j] == unique[j - 1] + 1) ++j;
      const hsize_t start[3] = {static_cast<hsize_t>(unique[i]), 0, 0};
      const hsize_t count[3] = {static_cast<hsize_t>(j - i), static_cast<hsize_t>(slots_), static_cast<hsize_t>(dim_)};
      H5Sselect_hyperslab(fspace.get(), H5S_SELECT_OR, start, nullptr, count, nullptr);
      i = j;
    }
    const hsize_t mdims[3] = {unique.size(), static_cast<hsize_t>(slots_), static_cast<hsize_t>(dim_)};
    data::Hid mspace(H5Screate_simple(3, mdims, nullptr));
    data::Hid type(H5Dget_type(targets_.get()));
    if (H5Dread(targets_.get(), type.get(), mspace.get(), fspace.get(), H5P_DEFAULT, out.data_ptr()) < 0) {
      throw CacheError(path_.string() + ": reading targets failed (truncated or corrupt)");
    }
  }
  if (unique.size() == rows.size() && std::equal(unique.begin(), unique.end(), rows.begin())) return out;
  std::vector<int64_t> position(rows.size());
  for (size_t k = 0; k < rows.size(); ++k) {
    position[k] = std::lower_bound(unique.begin(), unique.end(), rows[k]) - unique.begin();
  }
  return out.index_select(0, torch::tensor(position, torch::kInt64));
}

}  // namespace chimera::trainer::cache
