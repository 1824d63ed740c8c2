#pragma once
// Start-of-run chores shared by the stages: the run directory, the resolved
// config written (and printed) by rank 0, the data set and its loader options.
#include <filesystem>
#include <memory>
#include <string>

#include "data/batch_builder.h"
#include "data/batch_loader.h"
#include "data/episode_dataset.h"
#include "trainer/config/config.h"

namespace chimera::trainer {

// Creates `run_dir`; rank 0 writes <run_dir>/config.yaml and, if `print`, prints it.
void prepare_run_dir(const config::Config& config, const std::filesystem::path& run_dir, bool print);

// Opens a split's episodes, failing with a message that names the config key.
std::shared_ptr<data::EpisodeDataset> open_split(const config::Config& config, const std::string& split);

data::LoaderOptions loader_options(const config::Config& config);
// Whether host tensors bound for the training device go through page-locked memory: a CUDA
// device is asked for and present.
bool pin_host_memory(const config::Config& config);

// Sampler of this rank over `episodes`, `global_batch` split over the world.
data::SamplerOptions sampler_options(const config::Config& config, int64_t episodes, int rank, int world);

}  // namespace chimera::trainer
