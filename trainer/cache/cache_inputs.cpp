#include "trainer/cache/cache_inputs.h"

#include <nlohmann/json.hpp>

#include <filesystem>

#include "checkpoints/checkpoint.h"
#include "checkpoints/checkpoint_store.h"
#include "common/sha256.h"
#include "data/hdf5_util.h"

namespace chimera::trainer::cache {
namespace {

// The data_sha256 in a file's root `manifest` attribute ("" when absent).
std::string manifest_data_sha(const std::string& path) {
  std::lock_guard<std::mutex> lock(data::hdf5_mutex());
  data::hdf5_quiet();
  if (H5Fis_hdf5(path.c_str()) <= 0) return "";
  data::Hid fapl(H5Pcreate(H5P_FILE_ACCESS));
  H5Pset_fclose_degree(fapl.get(), H5F_CLOSE_STRONG);
  data::Hid file(H5Fopen(path.c_str(), H5F_ACC_RDONLY, fapl.get()));
  if (!file.valid()) return "";
  std::string text;
  if (!data::read_attr_string(file.get(), "manifest", text, path)) return "";
  try {
    return nlohmann::json::parse(text).value("data_sha256", "");
  } catch (const std::exception&) {
    return "";
  }
}

}  // namespace

TeacherIdentity teacher_identity(const std::string& path) {
  if (path.empty()) {
    throw std::invalid_argument("distill.teacher_checkpoint is empty: the teacher-target cache is built from, "
                                "and checked against, a trained teacher checkpoint");
  }
  const auto dir = checkpoints::CheckpointStore::resolve(path);
  const auto checkpoint = checkpoints::Checkpoint::open(dir, /*verify=*/false);
  TeacherIdentity id;
  id.checkpoint = dir.string();
  id.step = checkpoint.step();
  for (const auto& file : checkpoint.manifest().files) {
    if (file.name == "model-teacher.pt") id.sha256 = file.sha256;
  }
  if (id.sha256.empty()) throw std::invalid_argument(dir.string() + ": holds no teacher (no model-teacher.pt)");
  return id;
}

std::string data_set_sha256(data::EpisodeDataset& dataset) {
  const auto& files = dataset.files();
  std::vector<std::string> shas;
  for (const auto& file : files) {
    std::string sha = manifest_data_sha(file);
    if (sha.empty()) sha = common::Sha256::of_file(file);
    shas.push_back(sha);
  }
  if (shas.size() == 1) return shas[0];
  std::string lines;
  for (size_t i = 0; i < files.size(); ++i) {
    lines += std::filesystem::path(files[i]).filename().string() + ":" + shas[i] + "\n";
  }
  return common::Sha256::of_string(lines);
}

CacheIdentity wanted_identity(const config::Config& config, data::EpisodeDataset& dataset,
                              const TeacherIdentity& teacher) {
  CacheIdentity id;
  id.teacher_checkpoint = teacher.checkpoint;
  id.teacher_sha256 = teacher.sha256;
  id.teacher_step = teacher.step;
  id.data_path = config.data.train;
  id.data_sha256 = data_set_sha256(dataset);
  id.episodes = dataset.num_episodes();
  id.plan = PlanRecord::of(
      data::SegmentPlan(config.distill.min_len, config.distill.max_len, config.distill.segments, config.cache.stride));
  id.dtype = parse_dtype(config.cache.dtype);
  id.slots = config.model.teacher.tokens;  // B~ is the teacher's bottleneck, whatever the student
  id.dim = config.model.teacher.dim;
  return id;
}

}  // namespace chimera::trainer::cache
