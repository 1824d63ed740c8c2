#pragma once
// manifest.yaml: what a checkpoint directory holds, written by rank 0 last
// (after every other file is on disk) and read first at load. See FORMAT.md.
#include <cstdint>
#include <string>
#include <vector>

namespace chimera::checkpoints {

struct Manifest {
  static constexpr int kFormatVersion = 1;
  static constexpr const char* kFormatName = "chimera-checkpoint";
  static constexpr const char* kFileName = "manifest.yaml";
  static constexpr const char* kHashFileName = "manifest.sha256";  // sha256 of manifest.yaml
  static constexpr const char* kExtraFile = "extra.pt";            // global named tensors + blobs

  struct File {
    std::string name;  // relative to the checkpoint directory
    std::string sha256;
    int64_t bytes = 0;
  };
  struct Module {
    std::string name;
    int64_t tensors = 0;     // parameters + buffers stored
    int64_t parameters = 0;  // elements of the parameters (not buffers)
    std::vector<std::string> buffers;
  };
  struct Rank {
    int rank = 0;
    std::string cpu_rng;                // base64 of the CPU generator state
    std::vector<std::string> cuda_rng;  // base64, one per CUDA device of that rank
  };

  int format_version = kFormatVersion;
  int64_t step = 0;
  int64_t epoch = 0;
  int world_size = 1;
  std::string created;          // UTC, ISO 8601
  std::string chimera_version;  // of the writer
  std::string config;           // the resolved config (YAML text) of the run
  std::string config_sha256;
  std::vector<Module> modules;
  std::vector<std::string> optimizers;
  std::vector<std::string> tensors;  // names in extra.pt
  std::vector<std::string> blobs;    // names in extra.pt
  std::vector<Rank> ranks;
  std::vector<File> files;  // every file but manifest.yaml / manifest.sha256

  std::string to_yaml() const;
  // Throws std::invalid_argument naming `where` and the bad key.
  static Manifest from_yaml(const std::string& text, const std::string& where);

  const File* find_file(const std::string& name) const;
  const Module* find_module(const std::string& name) const;

  // File names inside a checkpoint directory.
  static std::string module_file(const std::string& module) { return "model-" + module + ".pt"; }
  static std::string optimizer_file(const std::string& name) { return "optim-" + name + ".pt"; }
  static std::string rank_file(int rank);
};

// Base64 (RFC 4648), for the RNG states kept in the manifest.
std::string base64_encode(const std::string& bytes);
std::string base64_decode(const std::string& text);  // throws std::invalid_argument

}  // namespace chimera::checkpoints
