#include "data/episode_writer.h"

#include <cstdio>
#include <filesystem>
#include <fstream>

#include "data/episode_schema.h"

namespace chimera::data {
namespace {

// The error model's settings as a JSON object, one member per field its visit() lists.
nlohmann::json odometry_error_json(OdometryErrorOptions options) {
  struct Writer {
    nlohmann::json& out;
    void field(const char* name, double value, const char*) { out[name] = value; }
  };
  nlohmann::json out = nlohmann::json::object();
  Writer writer{out};
  options.visit(writer);
  return out;
}

}  // namespace

EpisodeWriter::EpisodeWriter(std::string path, EpisodeFileHeader header)
    : path_(std::move(path)), header_(std::move(header)) {
  if (header_.simulator.empty()) header_.simulator = schema::kSimulator;
  if (header_.episodes < 1 || header_.length < 1 || header_.alt_per_episode < 0)
    throw DataError(path_ + ": cannot write a file with no episodes or frames");
  const auto parent = std::filesystem::path(path_).parent_path();
  if (!parent.empty()) std::filesystem::create_directories(parent);
  std::lock_guard<std::mutex> lock(hdf5_mutex());
  hdf5_quiet();
  Hid fcpl(H5Pcreate(H5P_FILE_CREATE));
  Hid fapl(H5Pcreate(H5P_FILE_ACCESS));
  H5Pset_fclose_degree(fapl.get(), H5F_CLOSE_STRONG);
  file_ = Hid(H5Fcreate(temp_path().c_str(), H5F_ACC_TRUNC, fcpl.get(), fapl.get()));
  if (!file_.valid()) throw DataError(temp_path() + ": cannot create HDF5 file");
  Hid gcpl(H5Pcreate(H5P_GROUP_CREATE));
  H5Pset_obj_track_times(gcpl.get(), 0);
  for (const char* g : {"frames", "alt", "episodes"}) {
    Hid group(H5Gcreate2(file_.get(), g, H5P_DEFAULT, gcpl.get(), H5P_DEFAULT));
    if (!group.valid()) throw DataError(temp_path() + ": cannot create group " + g);
  }
  const auto N = static_cast<hsize_t>(header_.episodes), T = static_cast<hsize_t>(header_.length);
  const auto A = static_cast<hsize_t>(header_.alt_per_episode), S = static_cast<hsize_t>(header_.camera.image_size);
  // Images: one gzip'd chunk per image with data.compression, else contiguous, so readers find
  // image (e, t) at a fixed file offset and read it without HDF5 (data/direct_frames.h).
  using Chunk = std::vector<hsize_t>;  // empty: contiguous
  const bool gzip = header_.compression > 0;
  create_dataset(schema::kFramesRgb, H5T_STD_U8LE, {N, T, S, S, 3}, gzip ? Chunk{1, 1, S, S, 3} : Chunk{}, true);
  create_dataset(schema::kFramesPose, H5T_IEEE_F32LE, {N, T, 7}, {1, T, 7}, false);
  create_dataset(schema::kFramesOdometry, H5T_IEEE_F32LE, {N, T, 7}, {1, T, 7}, false);
  // No alternative views: contiguous empty datasets.
  create_dataset(schema::kAltRgb, H5T_STD_U8LE, {N, A, S, S, 3}, A && gzip ? Chunk{1, 1, S, S, 3} : Chunk{}, true);
  create_dataset(schema::kAltPose, H5T_IEEE_F32LE, {N, A, 7}, A ? Chunk{1, A, 7} : Chunk{}, false);
  create_dataset(schema::kAltFirstSeen, H5T_STD_I32LE, {N, A}, A ? Chunk{1, A} : Chunk{}, false);
  create_dataset(schema::kEpisodeLength, H5T_STD_I32LE, {N}, {}, false);
  create_dataset(schema::kEpisodeSceneSeed, H5T_STD_I64LE, {N}, {}, false);

  const hid_t f = file_.get();
  const std::string& w = temp_path();
  write_attr_int(f, "schema_version", schema::kVersion, w);
  write_attr_string(f, "split", header_.split, w);
  write_attr_int(f, "image_size", header_.camera.image_size, w);
  write_attr_double(f, "forward_m", header_.forward_m, w);
  write_attr_double(f, "turn_deg", header_.turn_deg, w);
  write_attr_string(f, "simulator", header_.simulator, w);
  write_attr_double(f, "alt_radius_m", header_.alt_radius_m, w);
  write_attr_double(f, "odometry_noise", header_.odometry_noise, w);
  write_attr_double(f, "hfov_deg", header_.camera.hfov_deg, w);
  write_attr_double(f, "camera_height_m", header_.camera.camera_height, w);
  write_attr_double(f, "fx", header_.camera.focal(), w);
  write_attr_double(f, "fy", header_.camera.focal(), w);
  write_attr_double(f, "cx", header_.camera.center(), w);
  write_attr_double(f, "cy", header_.camera.center(), w);
}

EpisodeWriter::~EpisodeWriter() {
  if (finished_) return;
  {
    std::lock_guard<std::mutex> lock(hdf5_mutex());
    datasets_.clear();
    file_.reset();
  }
  std::error_code ec;
  std::filesystem::remove(temp_path(), ec);
}

hid_t EpisodeWriter::create_dataset(const std::string& name, hid_t type, const std::vector<hsize_t>& dims,
                                    const std::vector<hsize_t>& chunk, bool compress) {
  Hid space(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr));
  Hid dcpl(H5Pcreate(H5P_DATASET_CREATE));
  H5Pset_obj_track_times(dcpl.get(), 0);
  H5Pset_fill_time(dcpl.get(), H5D_FILL_TIME_IFSET);
  if (!chunk.empty()) {
    H5Pset_chunk(dcpl.get(), static_cast<int>(chunk.size()), chunk.data());
    if (compress && header_.compression > 0) {
      H5Pset_shuffle(dcpl.get());
      H5Pset_deflate(dcpl.get(), static_cast<unsigned>(header_.compression));
    }
  }
  Hid ds(H5Dcreate2(file_.get(), name.c_str(), type, space.get(), H5P_DEFAULT, dcpl.get(), H5P_DEFAULT));
  if (!ds.valid()) throw DataError(temp_path() + ": cannot create dataset " + name);
  const hid_t id = ds.get();
  datasets_[name] = std::move(ds);
  hashes_[name];
  return id;
}

void EpisodeWriter::write_rows(const std::string& name, hid_t mem_type, int64_t index, const void* data,
                               size_t row_bytes) {
  const hid_t ds = datasets_.at(name).get();
  Hid fspace(H5Dget_space(ds));
  const int rank = H5Sget_simple_extent_ndims(fspace.get());
  std::vector<hsize_t> dims(rank), start(rank, 0), count(rank);
  H5Sget_simple_extent_dims(fspace.get(), dims.data(), nullptr);
  count = dims;
  start[0] = static_cast<hsize_t>(index);
  count[0] = 1;
  hsize_t elements = 1;
  for (int k = 1; k < rank; ++k) elements *= dims[k];
  if (elements == 0) return;
  H5Sselect_hyperslab(fspace.get(), H5S_SELECT_SET, start.data(), nullptr, count.data(), nullptr);
  Hid mspace(H5Screate_simple(rank, count.data(), nullptr));
  if (H5Dwrite(ds, mem_type, mspace.get(), fspace.get(), H5P_DEFAULT, data) < 0)
    throw DataError(temp_path() + ": writing " + name + " row " + std::to_string(index) + " failed");
  hashes_[name].update(data, row_bytes);
}

void EpisodeWriter::write(int64_t index, const Episode& ep) {
  if (finished_) throw DataError(path_ + ": write after finish");
  if (index != next_) throw DataError(path_ + ": episodes must be written in order (got " + std::to_string(index) +
                                      ", expected " + std::to_string(next_) + ")");
  const auto S = header_.camera.image_size, T = header_.length, A = header_.alt_per_episode;
  const size_t frame = static_cast<size_t>(S * S * 3);
  if (ep.image_size != S || ep.length > T || ep.num_alt() != A ||
      ep.rgb.size() != static_cast<size_t>(ep.length) * frame)
    throw DataError(path_ + ": episode " + std::to_string(index) + " does not match the file's shapes");
  // Rows are always full length T: pad shorter episodes with zeros (episodes/length says how many are real).
  std::vector<uint8_t> rgb = ep.rgb;
  std::vector<float> pose = ep.pose, odom = ep.odometry;
  rgb.resize(static_cast<size_t>(T) * frame, 0);
  pose.resize(static_cast<size_t>(T) * 7, 0.f);
  odom.resize(static_cast<size_t>(T) * 7, 0.f);
  std::lock_guard<std::mutex> lock(hdf5_mutex());
  hdf5_quiet();
  write_rows(schema::kFramesRgb, H5T_NATIVE_UINT8, index, rgb.data(), rgb.size());
  write_rows(schema::kFramesPose, H5T_NATIVE_FLOAT, index, pose.data(), pose.size() * 4);
  write_rows(schema::kFramesOdometry, H5T_NATIVE_FLOAT, index, odom.data(), odom.size() * 4);
  write_rows(schema::kAltRgb, H5T_NATIVE_UINT8, index, ep.alt_rgb.data(), ep.alt_rgb.size());
  write_rows(schema::kAltPose, H5T_NATIVE_FLOAT, index, ep.alt_pose.data(), ep.alt_pose.size() * 4);
  write_rows(schema::kAltFirstSeen, H5T_NATIVE_INT32, index, ep.alt_first_seen.data(), ep.alt_first_seen.size() * 4);
  lengths_.push_back(static_cast<int32_t>(ep.length));
  seeds_.push_back(ep.scene_seed);
  ++next_;
}

nlohmann::json EpisodeWriter::finish(nlohmann::json manifest) {
  if (next_ != header_.episodes)
    throw DataError(path_ + ": finish after " + std::to_string(next_) + " of " + std::to_string(header_.episodes) +
                    " episodes");
  std::string data_sha;
  {
    std::lock_guard<std::mutex> lock(hdf5_mutex());
    hdf5_quiet();
    for (int64_t i = 0; i < header_.episodes; ++i) {
      // 1-row writes keep the hashing code path identical for every dataset.
      write_rows(schema::kEpisodeLength, H5T_NATIVE_INT32, i, &lengths_[i], 4);
      write_rows(schema::kEpisodeSceneSeed, H5T_NATIVE_INT64, i, &seeds_[i], 8);
    }
    nlohmann::json sha = nlohmann::json::object();
    common::Sha256 all;
    for (auto& [name, h] : hashes_) {  // std::map: sorted by name
      const std::string hex = h.hex_digest();
      sha[name] = hex;
      const std::string line = name + ":" + hex + "\n";
      all.update(line.data(), line.size());
    }
    data_sha = all.hex_digest();
    manifest["schema_version"] = schema::kVersion;
    manifest["simulator"] = header_.simulator;
    manifest["split"] = header_.split;
    manifest["counts"] = {{"episodes", header_.episodes},
                          {"length", header_.length},
                          {"alt_per_episode", header_.alt_per_episode},
                          {"frames", header_.episodes * header_.length}};
    manifest["motion"] = {{"forward_m", header_.forward_m}, {"turn_deg", header_.turn_deg}};
    manifest["camera"] = {{"image_size", header_.camera.image_size}, {"hfov_deg", header_.camera.hfov_deg},
                          {"camera_height_m", header_.camera.camera_height}, {"fx", header_.camera.focal()},
                          {"fy", header_.camera.focal()}, {"cx", header_.camera.center()},
                          {"cy", header_.camera.center()}};
    manifest["alt_radius_m"] = header_.alt_radius_m;
    manifest["odometry_noise"] = header_.odometry_noise;
    manifest["odometry_error"] = odometry_error_json(header_.odometry_error);
    manifest["sha256"] = sha;
    manifest["data_sha256"] = data_sha;
    write_attr_string(file_.get(), "manifest", manifest.dump(), temp_path());
    datasets_.clear();
    if (H5Fflush(file_.get(), H5F_SCOPE_GLOBAL) < 0) throw DataError(temp_path() + ": flush failed");
    file_.reset();
  }
  std::filesystem::rename(temp_path(), path_);
  finished_ = true;
  nlohmann::json sidecar = manifest;
  sidecar["file"] = std::filesystem::path(path_).filename().string();
  sidecar["file_sha256"] = common::Sha256::of_file(path_);
  const std::string side = path_ + ".manifest.json";
  {
    std::ofstream out(side + ".tmp");
    out << sidecar.dump(2) << "\n";
    if (!out) throw DataError(side + ": cannot write manifest");
  }
  std::filesystem::rename(side + ".tmp", side);
  return sidecar;
}

}  // namespace chimera::data
