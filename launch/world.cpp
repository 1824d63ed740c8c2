#include "launch/world.h"

#include <mpi.h>
#include <unistd.h>

#include <c10/core/impl/DeviceGuardImplInterface.h>
#include <torch/cuda.h>

#include <cstdio>
#include <cstdlib>

#include "launch/local_communicator.h"
#include "launch/mpi_communicator.h"
#include "launch/nccl_communicator.h"

namespace chimera::launch {
namespace {

World* g_world = nullptr;

void finalize_at_exit() {
  if (g_world) g_world->finalize();
}

std::string host_name() {
  char buf[256] = {0};
  if (gethostname(buf, sizeof(buf) - 1) != 0) return "?";
  return buf;
}

}  // namespace

World& World::init(const WorldOptions& options) {
  static std::once_flag once;
  std::call_once(once, [&] {
    g_world = new World(options);  // never deleted: communicators may outlive main's locals
    std::atexit(finalize_at_exit);
  });
  return *g_world;
}

World* World::current() { return g_world; }

World::World(const WorldOptions& options) : hostname_(host_name()) {
  info_ = discover_world(process_env());
  if (!info_.needs_mpi()) check_world_consistency(info_, 0, 1);
  if (info_.needs_mpi()) {
    int already = 0;
    MPI_Initialized(&already);
    if (!already) {
      int provided = 0;
      MPI_Init_thread(nullptr, nullptr, MPI_THREAD_MULTIPLE, &provided);
      mpi_initialized_ = true;
      thread_multiple_ = provided >= MPI_THREAD_MULTIPLE;
      if (provided < MPI_THREAD_SERIALIZED) {
        MPI_Finalize();
        mpi_initialized_ = false;
        throw LaunchError("launch: the MPI library does not support threads (MPI_THREAD_SERIALIZED needed)");
      }
    } else {
      int provided = 0;
      MPI_Query_thread(&provided);
      thread_multiple_ = provided >= MPI_THREAD_MULTIPLE;
    }
    int mpi_rank = 0, mpi_size = 1;
    MPI_Comm_rank(MPI_COMM_WORLD, &mpi_rank);
    MPI_Comm_size(MPI_COMM_WORLD, &mpi_size);
    try {
      check_world_consistency(info_, mpi_rank, mpi_size);
    } catch (...) {
      if (mpi_initialized_) MPI_Finalize();
      mpi_initialized_ = false;
      throw;
    }
    info_.rank = mpi_rank;
    info_.world_size = mpi_size;
    // Ranks that share memory share a host: their order there is the local rank.
    MPI_Comm local;
    MPI_Comm_split_type(MPI_COMM_WORLD, MPI_COMM_TYPE_SHARED, mpi_rank, MPI_INFO_NULL, &local);
    MPI_Comm_rank(local, &info_.local_rank);
    MPI_Comm_size(local, &info_.local_world_size);
    MPI_Comm_free(&local);
  }
  const int gpus = options.use_cuda ? static_cast<int>(torch::cuda::device_count()) : 0;
  const char* visible = std::getenv("CUDA_VISIBLE_DEVICES");
  const char* share = std::getenv("CHIMERA_SKIP_GPU_CHECK");
  const int index = select_cuda_device(info_.local_rank, info_.local_world_size, gpus,
                                       visible ? std::optional<std::string>(visible) : std::nullopt,
                                       share && std::string(share) == "1");
  if (index >= 0) {
    device_ = torch::Device(torch::kCUDA, static_cast<c10::DeviceIndex>(index));
    c10::impl::getDeviceGuardImpl(c10::DeviceType::CUDA)->setDevice(device_);
  }
}

CommunicatorPtr World::new_communicator(const CommunicatorOptions& options, std::optional<torch::Device> device) {
  const torch::Device dev = device.value_or(device_);
  if (options.backend != "auto" && options.backend != "mpi" && options.backend != "nccl")
    throw std::runtime_error("launch: unknown backend '" + options.backend + "' (auto|nccl|mpi)");
  if (options.timeout_s <= 0) throw std::runtime_error("launch: distributed.timeout_s must be > 0");
  std::lock_guard<std::mutex> lock(mutex_);
  if (finalized_) throw std::runtime_error("launch: new_communicator after World::finalize");
  if (info_.world_size == 1) return std::make_shared<LocalCommunicator>(dev.type());
  const bool nccl = options.backend == "nccl" || (options.backend == "auto" && dev.is_cuda());
  if (nccl) {
#if defined(CHIMERA_HAS_CUDA) && defined(CHIMERA_HAS_NCCL)
    if (!dev.is_cuda()) throw std::runtime_error("launch: backend nccl needs a CUDA device (got " + dev.str() + ")");
    auto comm = std::make_shared<NcclCommunicator>(MPI_COMM_WORLD, dev.index() < 0 ? 0 : dev.index(), options,
                                                   thread_multiple_);
    std::weak_ptr<NcclCommunicator> weak = comm;
    shutdowns_.push_back([weak] {
      if (auto c = weak.lock()) c->shutdown();
    });
    return comm;
#else
    throw std::runtime_error("launch: backend nccl requested but this build has no NCCL");
#endif
  }
  auto comm = std::make_shared<MpiCommunicator>(MPI_COMM_WORLD, options, thread_multiple_);
  std::weak_ptr<MpiCommunicator> weak = comm;
  shutdowns_.push_back([weak] {
    if (auto c = weak.lock()) c->shutdown();
  });
  return comm;
}

void World::abort(int exit_code, const std::string& message) {
  std::fprintf(stderr, "chimera: rank %d (host %s): %s; aborting the job\n", info_.rank, hostname_.c_str(),
               message.c_str());
  std::fflush(stderr);
  int finalized = 0;
  if (mpi_initialized_) MPI_Finalized(&finalized);
  if (mpi_initialized_ && !finalized) MPI_Abort(MPI_COMM_WORLD, exit_code);
  std::_Exit(exit_code);
}

void World::finalize() {
  std::vector<std::function<void()>> shutdowns;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (finalized_) return;
    finalized_ = true;
    shutdowns.swap(shutdowns_);
  }
  for (auto& shutdown : shutdowns) shutdown();
  if (mpi_initialized_) {
    int finalized = 0;
    MPI_Finalized(&finalized);
    if (!finalized) MPI_Finalize();
  }
}

}  // namespace chimera::launch
