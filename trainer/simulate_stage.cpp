#include "trainer/simulate_stage.h"

#include <algorithm>
#include <chrono>
#include <cstdio>

#include <iostream>

namespace chimera::trainer {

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
  o.episode.odometry_error = d.odometry_error;
  o.episode.motion.forward_m = d.forward_m;
  o.episode.motion.turn_deg = d.turn_deg;
  o.episode.motion.radius_m = d.agent_radius_m;
  o.episode.camera.image_size = d.image_size;
  o.episode.camera.hfov_deg = d.hfov_deg;
  o.episode.camera.camera_height = d.camera_height_m;
  // The manifest stores the config without the fields that cannot change the data (output
  // path, thread count), so the same data gives a byte-identical file wherever it is written.
  config::Config stored = config;
  stored.data.out = "";
  stored.data.threads = 0;
  o.config = config::to_yaml(stored);
  return o;
}

data::SimulateResult run_simulation(const config::Config& config) {
  const auto options = simulate_options(config);
  std::cout << "simulate: " << options.episodes << " " << options.split << " episodes x " << options.episode.length
            << " steps (+" << options.episode.alt_count << " alternative views), " << options.episode.camera.image_size
            << "px -> " << options.out << std::endl;
  // A line at every tenth of the episodes, at most one per 5 s: rate and ETA of a long split.
  const auto start = std::chrono::steady_clock::now();
  double last_print = -1e9;
  int64_t last_tenth = 0;
  auto progress = [&](int64_t done, int64_t total) {
    const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    const int64_t tenth = 10 * done / std::max<int64_t>(total, 1);
    if (done == total || tenth == last_tenth || elapsed - last_print < 5.0) return;
    last_tenth = tenth;
    last_print = elapsed;
    const double rate = static_cast<double>(done) / std::max(elapsed, 1e-9);
    std::printf("simulate: %lld/%lld episodes (%lld %%), %.3g episodes/s, eta %.0f s\n", static_cast<long long>(done),
                static_cast<long long>(total), static_cast<long long>(100 * done / total), rate,
                static_cast<double>(total - done) / rate);
    std::fflush(stdout);
  };
  auto result = data::simulate_split(options, progress);
  std::cout << "simulate: wrote " << result.path << " (" << result.frames << " frames in " << result.seconds
            << " s, data sha256 " << result.manifest.value("data_sha256", "") << ")" << std::endl;
  return result;
}

}  // namespace chimera::trainer
