#include "checkpoints/checkpoint.h"

#include <algorithm>
#include <set>
#include <sstream>
#include <stdexcept>

#include "checkpoints/durable_file.h"
#include "common/sha256.h"

namespace chimera::checkpoints {
namespace fs = std::filesystem;

namespace {

std::string first_line(const std::string& text) { return text.substr(0, text.find('\n')); }

std::string join(const std::vector<std::string>& items) {
  std::string out;
  for (const auto& s : items) out += (out.empty() ? "" : ", ") + s;
  return out.empty() ? "none" : out;
}

}  // namespace

std::string Checkpoint::where(const std::string& file) const { return (dir_ / file).string(); }

Checkpoint Checkpoint::open(const fs::path& dir, bool verify) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) {
    throw std::invalid_argument(dir.string() + ": no such checkpoint directory");
  }
  const fs::path manifest_path = dir / Manifest::kFileName;
  if (!fs::exists(manifest_path, ec)) {
    throw std::invalid_argument(manifest_path.string() + ": missing (not a complete checkpoint)");
  }
  std::string text;
  try {
    text = durable::read_file(manifest_path);
  } catch (const std::runtime_error& e) {
    throw std::invalid_argument(e.what());
  }
  // The manifest guards every other file; manifest.sha256 guards the manifest.
  const fs::path hash_path = dir / Manifest::kHashFileName;
  if (!fs::exists(hash_path, ec)) throw std::invalid_argument(hash_path.string() + ": missing");
  std::string recorded = durable::read_file(hash_path);
  recorded = recorded.substr(0, recorded.find_first_of(" \n"));
  if (recorded != common::Sha256::of_string(text)) {
    throw std::invalid_argument(manifest_path.string() + ": sha256 mismatch with manifest.sha256 (corrupt manifest)");
  }
  Checkpoint ckpt(dir, Manifest::from_yaml(text, manifest_path.string()));
  if (common::Sha256::of_string(ckpt.manifest_.config) != ckpt.manifest_.config_sha256) {
    throw std::invalid_argument(manifest_path.string() + ": config text does not match config_sha256");
  }
  // Every file the manifest describes must be listed with a checksum.
  for (const auto& m : ckpt.manifest_.modules) ckpt.require_listed(Manifest::module_file(m.name));
  for (const auto& o : ckpt.manifest_.optimizers) ckpt.require_listed(Manifest::optimizer_file(o));
  for (int r = 0; r < ckpt.manifest_.world_size; ++r) ckpt.require_listed(Manifest::rank_file(r));
  if (!ckpt.manifest_.tensors.empty() || !ckpt.manifest_.blobs.empty()) ckpt.require_listed(Manifest::kExtraFile);
  if (verify) ckpt.verify();
  return ckpt;
}

void Checkpoint::require_listed(const std::string& file) const {
  if (!manifest_.find_file(file)) {
    throw std::invalid_argument(where(Manifest::kFileName) + ": does not list " + file);
  }
}

std::string Checkpoint::verify_error() const {
  for (const auto& f : manifest_.files) {
    const fs::path path = dir_ / f.name;
    std::error_code ec;
    if (!fs::exists(path, ec)) return path.string() + ": missing file";
    const auto size = static_cast<int64_t>(fs::file_size(path, ec));
    if (ec) return path.string() + ": cannot stat (" + ec.message() + ")";
    if (size < f.bytes) {
      return path.string() + ": truncated (" + std::to_string(size) + " of " + std::to_string(f.bytes) + " bytes)";
    }
    if (size != f.bytes) {
      return path.string() + ": size " + std::to_string(size) + " differs from the manifest's " +
             std::to_string(f.bytes) + " bytes";
    }
    std::string digest;
    try {
      digest = common::Sha256::of_file(path);
    } catch (const std::exception& e) {
      return e.what();
    }
    if (digest != f.sha256) return path.string() + ": sha256 mismatch (corrupt file)";
  }
  return "";
}

void Checkpoint::verify() const {
  const std::string error = verify_error();
  if (!error.empty()) throw std::invalid_argument(error);
}

std::vector<std::string> Checkpoint::module_names() const {
  std::vector<std::string> names;
  for (const auto& m : manifest_.modules) names.push_back(m.name);
  return names;
}

NamedTensors Checkpoint::module_tensors(const std::string& module) const {
  if (!manifest_.find_module(module)) {
    throw std::invalid_argument(dir_.string() + ": no module '" + module + "' (it has: " + join(module_names()) + ")");
  }
  const std::string file = Manifest::module_file(module);
  torch::serialize::InputArchive archive;
  load_archive(dir_ / file, archive);
  return read_all(archive, where(file));
}

void Checkpoint::load_module(const std::string& name, torch::nn::Module& module) const {
  const NamedTensors saved = module_tensors(name);
  const NamedTensors live = checkpoints::module_tensors(module);
  std::map<std::string, const torch::Tensor*> saved_by_name;
  for (const auto& [key, t] : saved) saved_by_name[key] = &t;

  // Collect every difference so one message tells the whole story (first few shown).
  std::vector<std::string> problems;
  std::set<std::string> live_names;
  for (const auto& [key, t] : live) {
    live_names.insert(key);
    auto it = saved_by_name.find(key);
    if (it == saved_by_name.end()) {
      problems.push_back("parameter '" + key + "' is in the model but not in the checkpoint");
    } else if (!it->second->sizes().equals(t.sizes())) {
      problems.push_back("parameter '" + key + "' has shape " + shape_string(*it->second) + " in the checkpoint, " +
                         shape_string(t) + " in the model");
    } else if (it->second->scalar_type() != t.scalar_type()) {
      problems.push_back("parameter '" + key + "' has dtype " + std::string(c10::toString(it->second->scalar_type())) +
                         " in the checkpoint, " + c10::toString(t.scalar_type()) + " in the model");
    }
  }
  for (const auto& [key, t] : saved) {
    if (!live_names.count(key)) problems.push_back("parameter '" + key + "' is in the checkpoint but not in the model");
  }
  if (!problems.empty()) {
    std::ostringstream os;
    os << where(Manifest::module_file(name)) << ": architecture mismatch for module '" << name << "': " << problems[0];
    for (size_t i = 1; i < problems.size() && i < 4; ++i) os << "; " << problems[i];
    if (problems.size() > 4) os << "; and " << problems.size() - 4 << " more";
    throw std::invalid_argument(os.str());
  }
  torch::NoGradGuard no_grad;
  for (const auto& [key, t] : live) {
    torch::Tensor target = t;
    target.copy_(*saved_by_name.at(key));
  }
}

void Checkpoint::load_optimizer(const std::string& name, torch::optim::Optimizer& optimizer) const {
  if (std::find(manifest_.optimizers.begin(), manifest_.optimizers.end(), name) == manifest_.optimizers.end()) {
    throw std::invalid_argument(dir_.string() + ": no optimizer '" + name + "' (it has: " + join(manifest_.optimizers) + ")");
  }
  c10::optional<torch::Device> device = torch::kCPU;
  for (const auto& group : optimizer.param_groups()) {
    if (!group.params().empty()) {
      device = group.params()[0].device();
      break;
    }
  }
  const std::string file = Manifest::optimizer_file(name);
  torch::serialize::InputArchive archive;
  load_archive(dir_ / file, archive, device);
  try {
    optimizer.load(archive);
  } catch (const c10::Error& e) {
    throw std::invalid_argument(where(file) + ": optimizer state does not fit optimizer '" + name + "' (" +
                                first_line(e.what_without_backtrace()) + ")");
  }
}

bool Checkpoint::has_tensor(const std::string& name) const {
  return std::find(manifest_.tensors.begin(), manifest_.tensors.end(), name) != manifest_.tensors.end();
}

bool Checkpoint::has_blob(const std::string& name) const {
  return std::find(manifest_.blobs.begin(), manifest_.blobs.end(), name) != manifest_.blobs.end();
}

torch::Tensor Checkpoint::tensor(const std::string& name) const {
  if (!has_tensor(name)) {
    throw std::invalid_argument(dir_.string() + ": no tensor '" + name + "' (it has: " + join(manifest_.tensors) + ")");
  }
  torch::serialize::InputArchive archive;
  load_archive(dir_ / Manifest::kExtraFile, archive);
  torch::Tensor t;
  if (!archive.try_read("tensor." + name, t)) {
    throw std::invalid_argument(where(Manifest::kExtraFile) + ": tensor '" + name + "' is missing");
  }
  return t;
}

std::string Checkpoint::blob(const std::string& name) const {
  if (!has_blob(name)) {
    throw std::invalid_argument(dir_.string() + ": no blob '" + name + "' (it has: " + join(manifest_.blobs) + ")");
  }
  torch::serialize::InputArchive archive;
  load_archive(dir_ / Manifest::kExtraFile, archive);
  torch::Tensor t;
  if (!archive.try_read("blob." + name, t)) {
    throw std::invalid_argument(where(Manifest::kExtraFile) + ": blob '" + name + "' is missing");
  }
  return tensor_to_blob(t);
}

RankState Checkpoint::rank_state(int rank) const {
  if (rank < 0 || rank >= manifest_.world_size) {
    throw std::invalid_argument(dir_.string() + ": no state for rank " + std::to_string(rank) + " (written by " +
                                std::to_string(manifest_.world_size) + " ranks)");
  }
  const std::string file = Manifest::rank_file(rank);
  torch::serialize::InputArchive archive;
  load_archive(dir_ / file, archive);
  RankState state;
  state.rank = rank;
  for (auto& [key, t] : read_all(archive, where(file))) {
    if (key == "rng.cpu") {
      state.rng.cpu = t;
    } else if (key.rfind("rng.cuda.", 0) == 0) {
      const size_t index = std::stoul(key.substr(9));
      if (state.rng.cuda.size() <= index) state.rng.cuda.resize(index + 1);
      state.rng.cuda[index] = t;
    } else if (key.rfind("tensor.", 0) == 0) {
      state.tensors[key.substr(7)] = t;
    } else if (key.rfind("blob.", 0) == 0) {
      state.blobs[key.substr(5)] = tensor_to_blob(t);
    }
  }
  if (!state.rng.cpu.defined()) throw std::invalid_argument(where(file) + ": no CPU RNG state");
  return state;
}

void Checkpoint::require_world_size(int world_size) const {
  if (world_size != manifest_.world_size) {
    throw std::invalid_argument(dir_.string() + ": written by " + std::to_string(manifest_.world_size) +
                                " ranks, this run has " + std::to_string(world_size) +
                                ": per-rank RNG and sampler state cannot be restored exactly "
                                "(run with the same world size, or resume with re-sharding)");
  }
}

}  // namespace chimera::checkpoints
