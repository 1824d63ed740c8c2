// `chimera simulate --config F data.split=train data.episodes=N data.out=PATH`:
// generates Mem-RPE episodes with the built-in simulator into one HDF5 file
// (data/SCHEMA.md) plus "<PATH>.manifest.json".
#include <chrono>
#include <iostream>

#include "data/simulator.h"
#include "trainer/cli/command.h"

namespace chimera::cli {
namespace {

data::SimulateOptions simulate_options(const config::Config& config) {
  const auto& d = config.data;
  data::SimulateOptions o;
  o.split = d.split;
  o.out = !d.out.empty() ? d.out : (d.split == "train" ? d.train : d.split == "val" ? d.val : d.test);
  o.episodes = d.episodes;
  o.seed = d.seed;
  o.threads = d.threads;
  o.compression = d.compression;
  o.episode.length = d.episode_length;
  o.episode.alt_count = d.alt_per_episode;
  o.episode.alt_radius_m = d.alt_radius_m;
  o.episode.odometry_noise = d.odometry_noise;
  o.episode.motion.forward_m = d.forward_m;
  o.episode.motion.turn_deg = d.turn_deg;
  o.episode.motion.radius_m = d.agent_radius_m;
  o.episode.camera.image_size = d.image_size;
  o.episode.camera.hfov_deg = d.hfov_deg;
  o.episode.camera.camera_height = d.camera_height_m;
  o.config = config::to_yaml(config);
  return o;
}

}  // namespace

void add_simulate_command(CommandSet& commands) {
  static CommonArgs args;
  commands.add("simulate", "Generate Mem-RPE episodes with the built-in simulator into HDF5", args, [] {
    const config::Config config = args.load();
    const auto options = simulate_options(config);
    std::cout << "simulate: " << options.episodes << " " << options.split << " episodes x " << options.episode.length
              << " steps (+" << options.episode.alt_count << " alternative views), " << options.episode.camera.image_size
              << "px -> " << options.out << std::endl;
    const auto result = data::simulate_split(options);
    std::cout << "simulate: wrote " << result.path << " (" << result.frames << " frames in " << result.seconds
              << " s, data sha256 " << result.manifest.value("data_sha256", "") << ")" << std::endl;
    return 0;
  });
}

}  // namespace chimera::cli
