#pragma once
// `chimera simulate`: generates a split's episodes on all cores and writes them
// into one HDF5 file (EpisodeWriter: temporary name, renamed when complete, plus
// a manifest). Episode i uses scene_seed(split, seed, i) (split_seeds.h); each
// episode is a pure function of its seed and the options, so the file does not
// depend on the number of threads.
#include <nlohmann/json.hpp>

#include <cstdint>
#include <functional>
#include <string>

#include "data/episode_simulator.h"

namespace chimera::data {

struct SimulateOptions {
  std::string split = "train";
  std::string out;
  int64_t episodes = 1;
  int64_t seed = 0;
  int64_t threads = 0;  // 0 = hardware concurrency
  int64_t compression = 0;
  EpisodeOptions episode;
  nlohmann::json config;  // stored in the manifest (the resolved config), optional
};

struct SimulateResult {
  std::string path;
  int64_t episodes = 0, frames = 0;  // frames = observed + alternative views rendered
  double seconds = 0;
  nlohmann::json manifest;
};

SimulateResult simulate_split(const SimulateOptions& options,
                              const std::function<void(int64_t done, int64_t total)>& progress = {});

}  // namespace chimera::data
