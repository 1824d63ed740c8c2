#pragma once
// A checkpoint directory opened for reading (resume, `chimera checkpoint ...`).
//
//   auto ckpt = Checkpoint::open("runs/x/checkpoints/step-000500");  // verifies every sha256
//   ckpt.load_module("student", *student);     // refuses other architectures
//   ckpt.load_optimizer("student", optimizer);
//   RankState mine = ckpt.rank_state(rank);    // RNG + this rank's tensors/blobs
//   mine.rng.restore();
//
// Every refusal (missing/truncated/corrupt file, architecture mismatch) throws
// std::invalid_argument whose message names the checkpoint and the file or parameter.
#include <torch/torch.h>

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "checkpoints/manifest.h"
#include "checkpoints/rng_state.h"
#include "checkpoints/tensor_archive.h"

namespace chimera::checkpoints {

// What one rank contributed to a checkpoint.
struct RankState {
  int rank = 0;
  RngState rng;
  std::map<std::string, torch::Tensor> tensors;
  std::map<std::string, std::string> blobs;
};

class Checkpoint {
 public:
  // Reads and checks the manifest; with `verify`, also every file's size and sha256.
  static Checkpoint open(const std::filesystem::path& dir, bool verify = true);

  // Empty when every file is present with the recorded size and sha256, else the
  // first problem ("model-student.pt: sha256 mismatch ..."). Reads every file.
  std::string verify_error() const;
  void verify() const;  // throws std::invalid_argument with verify_error()

  const std::filesystem::path& dir() const { return dir_; }
  const Manifest& manifest() const { return manifest_; }
  int64_t step() const { return manifest_.step; }
  int64_t epoch() const { return manifest_.epoch; }
  int world_size() const { return manifest_.world_size; }
  const std::string& config() const { return manifest_.config; }
  std::vector<std::string> module_names() const;

  // The stored tensors of a module (CPU), keyed by dotted path, in stored order.
  NamedTensors module_tensors(const std::string& module) const;
  // Copies the stored tensors into `module` (any device) after checking that
  // names, shapes and dtypes match exactly; refuses otherwise, naming the parameter.
  void load_module(const std::string& name, torch::nn::Module& module) const;
  // Restores optimizer state (moments, step counts, param-group options), its
  // tensors placed on the device of the optimizer's first parameter.
  void load_optimizer(const std::string& name, torch::optim::Optimizer& optimizer) const;

  bool has_tensor(const std::string& name) const;
  torch::Tensor tensor(const std::string& name) const;
  bool has_blob(const std::string& name) const;
  std::string blob(const std::string& name) const;

  RankState rank_state(int rank) const;
  // Refuses (std::invalid_argument) when the run's world size differs from the
  // checkpoint's: per-rank RNG/sampler state cannot then be restored exactly.
  void require_world_size(int world_size) const;

 private:
  Checkpoint(std::filesystem::path dir, Manifest manifest) : dir_(std::move(dir)), manifest_(std::move(manifest)) {}
  std::string where(const std::string& file) const;  // "<dir>/<file>"
  void require_listed(const std::string& file) const;

  std::filesystem::path dir_;
  Manifest manifest_;
};

}  // namespace chimera::checkpoints
