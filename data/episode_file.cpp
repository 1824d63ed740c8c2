#include "data/episode_file.h"

#include <filesystem>
#include <sstream>

#include "data/direct_frames.h"
#include "data/episode_schema.h"

namespace chimera::data {
namespace {

std::string dims_string(const std::vector<hsize_t>& d) {
  std::ostringstream os;
  os << "[";
  for (size_t k = 0; k < d.size(); ++k) os << (k ? ", " : "") << d[k];
  os << "]";
  return os.str();
}

struct Expect {
  const char* name;
  H5T_class_t cls;
  size_t size;
  bool is_signed;
  const char* dtype;  // for messages
};

}  // namespace

EpisodeFile::EpisodeFile(std::string path, int64_t chunk_cache_mb)
    : path_(std::move(path)), chunk_cache_mb_(chunk_cache_mb) {}

EpisodeFile::~EpisodeFile() {
  std::lock_guard<std::mutex> lock(hdf5_mutex());
  direct_rgb_.reset();
  direct_alt_.reset();
  datasets_.clear();
  file_.reset();
}

bool EpisodeFile::reads_images_directly() {
  std::lock_guard<std::mutex> lock(hdf5_mutex());
  hdf5_quiet();
  if (!opened_) open_locked();
  return direct_rgb_ && direct_alt_;
}

const EpisodeFileInfo& EpisodeFile::info() {
  std::lock_guard<std::mutex> lock(hdf5_mutex());
  hdf5_quiet();
  if (!opened_) open_locked();
  return info_;
}

void EpisodeFile::open_locked() {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (!fs::exists(path_, ec)) throw DataError(path_ + ": no such file");
  if (fs::is_directory(path_, ec)) throw DataError(path_ + ": is a directory, not an HDF5 episode file");
  if (H5Fis_hdf5(path_.c_str()) <= 0) throw DataError(path_ + ": not an HDF5 file");
  Hid fapl(H5Pcreate(H5P_FILE_ACCESS));
  H5Pset_fclose_degree(fapl.get(), H5F_CLOSE_STRONG);
  file_ = Hid(H5Fopen(path_.c_str(), H5F_ACC_RDONLY, fapl.get()));
  if (!file_.valid()) throw DataError(path_ + ": cannot open HDF5 file (truncated or corrupt)");
  const hid_t f = file_.get();
  info_ = EpisodeFileInfo{};
  info_.path = path_;
  if (!read_attr_int(f, "schema_version", info_.schema_version, path_))
    throw DataError(path_ + ": missing root attribute 'schema_version' (not a Chimera episode file?)");
  if (info_.schema_version != schema::kVersion)
    throw DataError(path_ + ": unknown schema_version " + std::to_string(info_.schema_version) +
                    " (this build reads " + std::to_string(schema::kVersion) + ")");
  auto need = [&](bool ok, const char* attr) {
    if (!ok) throw DataError(path_ + ": missing root attribute '" + std::string(attr) + "'");
  };
  need(read_attr_string(f, "split", info_.split, path_), "split");
  need(read_attr_int(f, "image_size", info_.image_size, path_), "image_size");
  need(read_attr_double(f, "forward_m", info_.forward_m, path_), "forward_m");
  need(read_attr_double(f, "turn_deg", info_.turn_deg, path_), "turn_deg");
  need(read_attr_string(f, "simulator", info_.simulator, path_), "simulator");
  read_attr_double(f, "alt_radius_m", info_.alt_radius_m, path_);

  const Expect expects[] = {
      {schema::kFramesRgb, H5T_INTEGER, 1, false, "uint8"},
      {schema::kFramesPose, H5T_FLOAT, 4, true, "float32"},
      {schema::kFramesOdometry, H5T_FLOAT, 4, true, "float32"},
      {schema::kAltRgb, H5T_INTEGER, 1, false, "uint8"},
      {schema::kAltPose, H5T_FLOAT, 4, true, "float32"},
      {schema::kAltFirstSeen, H5T_INTEGER, 4, true, "int32"},
      {schema::kEpisodeLength, H5T_INTEGER, 4, true, "int32"},
      {schema::kEpisodeSceneSeed, H5T_INTEGER, 8, true, "int64"},
  };
  std::map<std::string, std::vector<hsize_t>> dims;
  for (const auto& e : expects) {
    const std::string name = e.name;
    const std::string group = name.substr(0, name.find('/'));
    if (H5Lexists(f, group.c_str(), H5P_DEFAULT) <= 0 || H5Lexists(f, e.name, H5P_DEFAULT) <= 0)
      throw DataError(path_ + ": " + name + ": missing dataset");
    Hid dapl(H5Pcreate(H5P_DATASET_ACCESS));
    H5Pset_chunk_cache(dapl.get(), 12421, static_cast<size_t>(chunk_cache_mb_) << 20, 0.75);
    Hid ds(H5Dopen2(f, e.name, dapl.get()));
    if (!ds.valid()) throw DataError(path_ + ": " + name + ": cannot open dataset");
    Hid type(H5Dget_type(ds.get()));
    const bool sign_ok = e.cls != H5T_INTEGER || (H5Tget_sign(type.get()) == H5T_SGN_2) == e.is_signed;
    if (H5Tget_class(type.get()) != e.cls || H5Tget_size(type.get()) != e.size || !sign_ok)
      throw DataError(path_ + ": " + name + ": wrong dtype (expected " + e.dtype + ")");
    Hid space(H5Dget_space(ds.get()));
    const int rank = H5Sget_simple_extent_ndims(space.get());
    std::vector<hsize_t> d(std::max(rank, 0));
    H5Sget_simple_extent_dims(space.get(), d.data(), nullptr);
    dims[name] = d;
    datasets_[name] = std::move(ds);
  }
  const auto& rgb = dims[schema::kFramesRgb];
  const auto S = static_cast<hsize_t>(info_.image_size);
  auto shape_error = [&](const std::string& name, const std::string& expected) {
    throw DataError(path_ + ": " + name + ": wrong shape " + dims_string(dims[name]) + " (expected " + expected + ")");
  };
  if (rgb.size() != 5 || rgb[2] != S || rgb[3] != S || rgb[4] != 3)
    shape_error(schema::kFramesRgb, "[N, T, " + std::to_string(S) + ", " + std::to_string(S) + ", 3]");
  const hsize_t N = rgb[0], T = rgb[1];
  const auto& alt = dims[schema::kAltRgb];
  if (alt.size() != 5 || alt[0] != N || alt[2] != S || alt[3] != S || alt[4] != 3)
    shape_error(schema::kAltRgb, "[N, A, S, S, 3] with N, S of frames/rgb");
  const hsize_t A = alt[1];
  const std::string sN = std::to_string(N), sT = std::to_string(T), sA = std::to_string(A);
  auto expect_dims = [&](const char* name, const std::vector<hsize_t>& want, const std::string& text) {
    if (dims[name] != want) shape_error(name, text);
  };
  expect_dims(schema::kFramesPose, {N, T, 7}, "[" + sN + ", " + sT + ", 7]");
  expect_dims(schema::kFramesOdometry, {N, T, 7}, "[" + sN + ", " + sT + ", 7]");
  expect_dims(schema::kAltPose, {N, A, 7}, "[" + sN + ", " + sA + ", 7]");
  expect_dims(schema::kAltFirstSeen, {N, A}, "[" + sN + ", " + sA + "]");
  expect_dims(schema::kEpisodeLength, {N}, "[" + sN + "]");
  expect_dims(schema::kEpisodeSceneSeed, {N}, "[" + sN + "]");
  info_.episodes = static_cast<int64_t>(N);
  info_.length = static_cast<int64_t>(T);
  info_.alt_per_episode = static_cast<int64_t>(A);
  info_.lengths.resize(N);
  info_.scene_seeds.resize(N);
  if (N > 0) {
    if (H5Dread(datasets_[schema::kEpisodeLength].get(), H5T_NATIVE_INT32, H5S_ALL, H5S_ALL, H5P_DEFAULT,
                info_.lengths.data()) < 0)
      throw DataError(path_ + ": " + schema::kEpisodeLength + ": read failed (truncated file?)");
    if (H5Dread(datasets_[schema::kEpisodeSceneSeed].get(), H5T_NATIVE_INT64, H5S_ALL, H5S_ALL, H5P_DEFAULT,
                info_.scene_seeds.data()) < 0)
      throw DataError(path_ + ": " + schema::kEpisodeSceneSeed + ": read failed (truncated file?)");
  }
  for (hsize_t i = 0; i < N; ++i) {
    const int64_t len = info_.lengths[i];
    if (len < 1 || static_cast<hsize_t>(len) > T)
      throw DataError(path_ + ": " + schema::kEpisodeLength + "[" + std::to_string(i) + "] = " + std::to_string(len) +
                      " is outside [1, " + sT + "] (the length of frames/rgb)");
  }
  direct_rgb_ = DirectFrames::probe(f, dataset(schema::kFramesRgb), path_, schema::kFramesRgb);
  if (A > 0) direct_alt_ = DirectFrames::probe(f, dataset(schema::kAltRgb), path_, schema::kAltRgb);
  opened_ = true;
}

int64_t EpisodeFile::check_episode(int64_t e) {
  if (e < 0 || e >= info_.episodes)
    throw DataError(path_ + ": episode " + std::to_string(e) + " out of range [0, " + std::to_string(info_.episodes) +
                    ")");
  return e;
}

hid_t EpisodeFile::dataset(const char* name) { return datasets_.at(name).get(); }

void EpisodeFile::read_range(const char* name, hid_t mem_type, int64_t e, int64_t start, int64_t count,
                             const std::vector<hsize_t>& inner, void* out) {
  if (count == 0) return;
  const hid_t ds = dataset(name);
  Hid fspace(H5Dget_space(ds));
  std::vector<hsize_t> off{static_cast<hsize_t>(e), static_cast<hsize_t>(start)};
  std::vector<hsize_t> cnt{1, static_cast<hsize_t>(count)};
  for (hsize_t d : inner) off.push_back(0), cnt.push_back(d);
  H5Sselect_hyperslab(fspace.get(), H5S_SELECT_SET, off.data(), nullptr, cnt.data(), nullptr);
  Hid mspace(H5Screate_simple(static_cast<int>(cnt.size()), cnt.data(), nullptr));
  if (H5Dread(ds, mem_type, mspace.get(), fspace.get(), H5P_DEFAULT, out) < 0)
    throw DataError(path_ + ": " + name + ": read of episode " + std::to_string(e) + " failed (truncated file?)");
}

void EpisodeFile::read_rows(const char* name, hid_t mem_type, int64_t e, const std::vector<int64_t>& rows,
                            const std::vector<hsize_t>& inner, void* out) {
  size_t row_bytes = H5Tget_size(mem_type);
  for (hsize_t d : inner) row_bytes *= d;
  for (size_t k = 0; k < rows.size(); ++k)
    read_range(name, mem_type, e, rows[k], 1, inner, static_cast<uint8_t*>(out) + k * row_bytes);
}

torch::Tensor EpisodeFile::read_rgb(int64_t e, int64_t start, int64_t count) {
  const auto S = info().image_size;
  auto out = torch::empty({std::max<int64_t>(count, 0), S, S, 3}, torch::kUInt8);
  read_rgb_into(e, start, count, out);
  return out;
}

void EpisodeFile::read_rgb_into(int64_t e, int64_t start, int64_t count, const torch::Tensor& out) {
  std::unique_lock<std::mutex> lock(hdf5_mutex());
  hdf5_quiet();
  if (!opened_) open_locked();
  check_episode(e);
  const int64_t len = info_.lengths[e];
  if (start < 0 || count < 0 || start + count > len)
    throw DataError(path_ + ": " + schema::kFramesRgb + ": frames [" + std::to_string(start) + ", " +
                    std::to_string(start + count) + ") outside episode " + std::to_string(e) + " of length " +
                    std::to_string(len));
  const auto S = info_.image_size;
  TORCH_CHECK(out.scalar_type() == torch::kUInt8 && out.is_contiguous() && out.device().is_cpu() &&
                  out.sizes() == torch::IntArrayRef({count, S, S, 3}),
              "EpisodeFile::read_rgb_into: out must be a contiguous CPU uint8 (", count, ", ", S, ", ", S,
              ", 3) tensor, got ", out.sizes());
  if (direct_rgb_) {
    lock.unlock();  // the read needs no HDF5
    direct_rgb_->read_range(e, start, count, out.data_ptr<uint8_t>());
    return;
  }
  read_range(schema::kFramesRgb, H5T_NATIVE_UINT8, e, start, count,
             {static_cast<hsize_t>(S), static_cast<hsize_t>(S), 3}, out.data_ptr());
}

torch::Tensor EpisodeFile::read_rgb_at(int64_t e, const std::vector<int64_t>& steps) {
  std::unique_lock<std::mutex> lock(hdf5_mutex());
  hdf5_quiet();
  if (!opened_) open_locked();
  check_episode(e);
  for (int64_t s : steps)
    if (s < 0 || s >= info_.lengths[e])
      throw DataError(path_ + ": " + schema::kFramesRgb + ": step " + std::to_string(s) + " outside episode " +
                      std::to_string(e));
  return read_image_rows(lock, direct_rgb_.get(), schema::kFramesRgb, e, steps);
}

torch::Tensor EpisodeFile::read_image_rows(std::unique_lock<std::mutex>& lock, const DirectFrames* direct,
                                           const char* name, int64_t e, const std::vector<int64_t>& rows) {
  const auto S = info_.image_size;
  const int64_t n = static_cast<int64_t>(rows.size());
  if (direct) {
    lock.unlock();  // the allocation and the read need no HDF5
    auto out = torch::empty({n, S, S, 3}, torch::kUInt8);
    direct->read(e, rows, out.data_ptr<uint8_t>());
    return out;
  }
  auto out = torch::empty({n, S, S, 3}, torch::kUInt8);
  read_rows(name, H5T_NATIVE_UINT8, e, rows, {static_cast<hsize_t>(S), static_cast<hsize_t>(S), 3}, out.data_ptr());
  return out;
}

void EpisodeFile::require_finite(const torch::Tensor& rows, const char* dataset, int64_t e) const {
  const auto bad = torch::logical_not(torch::isfinite(rows)).any(-1).nonzero();
  if (bad.numel() == 0) return;
  throw DataError(path_ + ": " + dataset + " of episode " + std::to_string(e) + " holds a non-finite value (row " +
                  std::to_string(bad[0][0].item<int64_t>()) + ")");
}

torch::Tensor EpisodeFile::read_poses(int64_t e) {
  std::lock_guard<std::mutex> lock(hdf5_mutex());
  hdf5_quiet();
  if (!opened_) open_locked();
  check_episode(e);
  auto out = torch::empty({info_.lengths[e], 7}, torch::kFloat32);
  read_range(schema::kFramesPose, H5T_NATIVE_FLOAT, e, 0, info_.lengths[e], {7}, out.data_ptr());
  require_finite(out, schema::kFramesPose, e);
  return out;
}

torch::Tensor EpisodeFile::read_odometry(int64_t e) {
  std::lock_guard<std::mutex> lock(hdf5_mutex());
  hdf5_quiet();
  if (!opened_) open_locked();
  check_episode(e);
  auto out = torch::empty({info_.lengths[e], 7}, torch::kFloat32);
  read_range(schema::kFramesOdometry, H5T_NATIVE_FLOAT, e, 0, info_.lengths[e], {7}, out.data_ptr());
  require_finite(out, schema::kFramesOdometry, e);
  return out;
}

torch::Tensor EpisodeFile::read_alt_rgb_at(int64_t e, const std::vector<int64_t>& indices) {
  std::unique_lock<std::mutex> lock(hdf5_mutex());
  hdf5_quiet();
  if (!opened_) open_locked();
  check_episode(e);
  for (int64_t a : indices)
    if (a < 0 || a >= info_.alt_per_episode)
      throw DataError(path_ + ": " + schema::kAltRgb + ": view " + std::to_string(a) + " out of range");
  return read_image_rows(lock, direct_alt_.get(), schema::kAltRgb, e, indices);
}

torch::Tensor EpisodeFile::read_alt_poses(int64_t e) {
  std::lock_guard<std::mutex> lock(hdf5_mutex());
  hdf5_quiet();
  if (!opened_) open_locked();
  check_episode(e);
  auto out = torch::empty({info_.alt_per_episode, 7}, torch::kFloat32);
  read_range(schema::kAltPose, H5T_NATIVE_FLOAT, e, 0, info_.alt_per_episode, {7}, out.data_ptr());
  require_finite(out, schema::kAltPose, e);
  return out;
}

torch::Tensor EpisodeFile::read_alt_first_seen(int64_t e) {
  std::lock_guard<std::mutex> lock(hdf5_mutex());
  hdf5_quiet();
  if (!opened_) open_locked();
  check_episode(e);
  auto out = torch::empty({info_.alt_per_episode}, torch::kInt32);
  read_range(schema::kAltFirstSeen, H5T_NATIVE_INT32, e, 0, info_.alt_per_episode, {}, out.data_ptr());
  const int32_t* p = out.data_ptr<int32_t>();
  for (int64_t a = 0; a < info_.alt_per_episode; ++a)
    if (p[a] < 0 || p[a] >= info_.lengths[e])
      throw DataError(path_ + ": " + schema::kAltFirstSeen + "[" + std::to_string(e) + ", " + std::to_string(a) +
                      "] = " + std::to_string(p[a]) + " is outside the episode (length " +
                      std::to_string(info_.lengths[e]) + ")");
  return out;
}

}  // namespace chimera::data
