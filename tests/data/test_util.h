#pragma once
// Shared fixtures of the data tests: small simulated files in a temporary directory.
#include <ftw.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <string>

#include "data/simulator.h"

namespace chimera::data::testing {

// Removes a directory tree. (std::filesystem::remove_all resolves to a broken copy
// exported by libtorch.so in some wheels and crashes; nftw is safe.)
inline void remove_tree(const std::string& dir) {
  nftw(dir.c_str(), [](const char* p, const struct stat*, int, struct FTW*) { return ::remove(p); }, 16,
       FTW_DEPTH | FTW_PHYS);
}

inline std::string temp_dir(const std::string& name) {
  auto dir = std::filesystem::temp_directory_path() / ("chimera_data_test_" + name + "_" + std::to_string(::getpid()));
  remove_tree(dir.string());
  std::filesystem::create_directories(dir);
  return dir.string();
}

inline SimulateOptions tiny_options(const std::string& out, const std::string& split = "train", int64_t episodes = 3) {
  SimulateOptions o;
  o.split = split;
  o.out = out;
  o.episodes = episodes;
  o.threads = 2;
  o.episode.length = 48;
  o.episode.alt_count = 8;
  o.episode.camera.image_size = 28;
  return o;
}

}  // namespace chimera::data::testing
