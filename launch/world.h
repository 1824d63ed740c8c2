#pragma once
// The process group of this job: who we are (rank, world size, local rank on
// the host), which device we drive, and the communicators (DESIGN.md §7).
//
//   auto& world = chimera::launch::World::init();   // once, early in main
//   auto comm = world.new_communicator(options);  // CommunicatorOptions{backend, timeout_s}
//
// A plain process (no mpirun / srun) is a world of one and never touches MPI.
// Under mpirun or srun, MPI is initialized (MPI_THREAD_MULTIPLE) on the first
// init() and finalized at exit.
#include <torch/torch.h>

#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "launch/communicator.h"
#include "launch/world_info.h"

namespace chimera::launch {

struct WorldOptions {
  bool use_cuda = true;  // map each process to a GPU when CUDA sees any
};

class World {
 public:
  // Idempotent: later calls return the first world (their options are ignored).
  // Throws LaunchError on an inconsistent launch (e.g. srun singletons).
  static World& init(const WorldOptions& options = {});
  static World& get() { return init(); }
  // The world if init() has run, else null (does not initialise MPI).
  static World* current();

  const WorldInfo& info() const { return info_; }
  int rank() const { return info_.rank; }
  int size() const { return info_.world_size; }
  int local_rank() const { return info_.local_rank; }
  int local_size() const { return info_.local_world_size; }
  bool is_rank0() const { return info_.rank == 0; }
  Launcher launcher() const { return info_.launcher; }
  bool uses_mpi() const { return mpi_initialized_; }
  const std::string& hostname() const { return hostname_; }
  // cuda:<local GPU> (one process per GPU) or cpu.
  torch::Device device() const { return device_; }

  // A new communicator for tensors on `device` (default: device()). Collective:
  // every rank creates its communicators in the same order. World size 1 gives
  // a LocalCommunicator; otherwise backend "auto" picks NCCL for CUDA, MPI for CPU.
  CommunicatorPtr new_communicator(const CommunicatorOptions& options = {},
                                   std::optional<torch::Device> device = std::nullopt);

  // Ends every rank now (MPI_Abort), e.g. after an error on one rank that the
  // others would otherwise wait on until the timeout.
  [[noreturn]] void abort(int exit_code, const std::string& message);

  // Stops the communicators and finalizes MPI; runs at exit.
  void finalize();

 private:
  explicit World(const WorldOptions& options);

  WorldInfo info_;
  bool mpi_initialized_ = false;
  bool thread_multiple_ = false;
  bool finalized_ = false;
  std::string hostname_;
  torch::Device device_{torch::kCPU};
  std::mutex mutex_;
  std::vector<std::function<void()>> shutdowns_;  // of the live communicators
};

}  // namespace chimera::launch
