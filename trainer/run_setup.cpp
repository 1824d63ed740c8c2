#include "trainer/run_setup.h"

#include <fstream>
#include <iostream>

#include "launch/rank_zero.h"

namespace chimera::trainer {

void prepare_run_dir(const config::Config& config, const std::filesystem::path& run_dir, bool print) {
  launch::rank_zero_only([&] {
    std::filesystem::create_directories(run_dir);
    const std::string text = config::to_yaml(config);
    std::ofstream(run_dir / "config.yaml") << text;
    // The path, not the ~180 lines: a requeued job restarts many times (`chimera config print` shows it).
    if (print) std::cout << "config: the resolved settings are in " << (run_dir / "config.yaml").string() << "\n";
  });
}

std::shared_ptr<data::EpisodeDataset> open_split(const config::Config& config, const std::string& split) {
  const std::string& path = split == "train" ? config.data.train : split == "val" ? config.data.val : config.data.test;
  if (!std::filesystem::exists(path)) {
    throw std::runtime_error("data." + split + ": " + path +
                             " does not exist (make it with `chimera simulate data.split=" + split + "`)");
  }
  return std::make_shared<data::EpisodeDataset>(path, config.data.chunk_cache_mb);
}

data::LoaderOptions loader_options(const config::Config& config) {
  data::LoaderOptions options;
  options.threads = config.data.loader_threads;
  options.prefetch = config.data.prefetch_batches;
  options.seed = static_cast<uint64_t>(config.train.seed);
  // Batches for a GPU are built into page-locked memory, so `.to(device, non_blocking=true)`
  // is a real asynchronous DMA that overlaps the host's next launches.
  options.pin_memory = pin_host_memory(config);
  return options;
}

bool pin_host_memory(const config::Config& config) {
  return config.train.device != "cpu" && torch::cuda::is_available();
}

data::SamplerOptions sampler_options(const config::Config& config, int64_t episodes, int rank, int world) {
  if (config.train.batch_size % world != 0) {
    throw std::invalid_argument("train.batch_size=" + std::to_string(config.train.batch_size) +
                                " is the global batch and must be divisible by the world size " +
                                std::to_string(world));
  }
  data::SamplerOptions options;
  options.num_episodes = episodes;
  options.rank = rank;
  options.world = world;
  options.seed = static_cast<uint64_t>(config.train.seed);
  options.batch_size = config.train.batch_size / world;
  options.drop = config.data.uneven == "drop";
  return options;
}

}  // namespace chimera::trainer
