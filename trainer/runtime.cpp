#include "trainer/runtime.h"

#include <torch/torch.h>

#include <algorithm>
#include <cstring>
#include <iostream>
#include <stdexcept>
#include <vector>

#ifdef CHIMERA_HAS_CUDA
#include <ATen/cuda/CUDAContext.h>
#endif

#include "launch/world.h"
#include "models/attention.h"
#include "monitoring/monitor.h"
#include "trainer/config/config.h"

namespace chimera::trainer {

torch::Device training_device(const config::TrainConfig& train) {
  auto& world = launch::World::init({/*use_cuda=*/train.device != "cpu"});
  models::select_attention_kernels(train.attention_kernel);
  if (train.device == "cuda" && !world.device().is_cuda()) {
    throw std::invalid_argument("train.device=cuda but no CUDA device is visible to rank " +
                                std::to_string(world.rank()));
  }
  if (train.device == "cpu") return torch::Device(torch::kCPU);
  return world.device();
}

std::string device_name(const torch::Device& device) {
#ifdef CHIMERA_HAS_CUDA
  if (device.is_cuda()) return at::cuda::getDeviceProperties(device.index() < 0 ? 0 : device.index())->name;
#endif
  return "cpu (" + std::to_string(at::get_num_threads()) + " threads)";
}

launch::CommunicatorOptions communicator_options(const config::DistributedConfig& config) {
  launch::CommunicatorOptions options;
  options.backend = config.backend;
  options.timeout_s = config.timeout_s;
  return options;
}

std::unique_ptr<monitoring::Monitor> start_monitor(const config::Config& config, launch::Communicator& comm,
                                                   const std::string& stage, int64_t checkpoint_every_steps) {
  if (!config.monitoring.enabled) return nullptr;
  auto& world = launch::World::get();
  monitoring::RankInfo rank_info{world.rank(), world.local_rank(), world.size(), world.hostname()};
  auto monitor = std::make_unique<monitoring::Monitor>(config.monitoring.options(checkpoint_every_steps), rank_info,
                                                       monitoring::parse_stage(stage));
  // Rank 0 lists every rank's endpoint for Prometheus' file service discovery.
  const std::string mine = monitor->endpoint();
  auto bytes = torch::zeros({256}, torch::kUInt8);
  std::memcpy(bytes.data_ptr(), mine.data(), std::min<size_t>(mine.size(), 255));
  const auto gathered = comm.all_gather(bytes, "monitoring-endpoints");
  std::vector<std::string> endpoints;
  for (int64_t r = 0; r < gathered.size(0); ++r) {
    endpoints.emplace_back(reinterpret_cast<const char*>(gathered[r].contiguous().data_ptr<uint8_t>()));
  }
  monitor->publish_targets(endpoints);
  if (comm.rank() == 0) {
    std::string listed;
    for (const auto& endpoint : endpoints)
      if (!endpoint.empty()) listed += (listed.empty() ? "" : ", ") + endpoint;
    if (!listed.empty()) std::cout << "monitoring: /metrics served at " << listed << "\n";
  }
  return monitor;
}

}  // namespace chimera::trainer
