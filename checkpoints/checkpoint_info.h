#pragma once
// `chimera checkpoint info`: what a checkpoint holds and whether it verifies.
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include "checkpoints/manifest.h"

namespace chimera::checkpoints {

struct CheckpointInfo {
  std::filesystem::path dir;
  Manifest manifest;
  bool valid = false;
  std::string problem;  // why not valid (names the file)
  int64_t parameters = 0;  // elements of every module's parameters
  int64_t bytes = 0;       // of every listed file
  std::vector<std::pair<std::string, std::string>> config_summary;  // dotted key -> value

  // Reads the manifest (std::invalid_argument if unreadable), then verifies every file.
  static CheckpointInfo inspect(const std::filesystem::path& dir);
  std::string to_text() const;
  std::string to_json() const;  // one object; includes the full config text
};

}  // namespace chimera::checkpoints
