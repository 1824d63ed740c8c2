#include "launch/world_info.h"

#include <cstdlib>
#include <sstream>

namespace chimera::launch {
namespace {

int parse_int(const EnvLookup& env, const std::string& key, int fallback, bool required) {
  auto value = env(key);
  if (!value || value->empty()) {
    if (required) throw LaunchError("launch: environment variable " + key + " is not set");
    return fallback;
  }
  try {
    size_t used = 0;
    int parsed = std::stoi(*value, &used);
    if (used != value->size()) throw std::invalid_argument("trailing characters");
    return parsed;
  } catch (const std::exception&) {
    throw LaunchError("launch: " + key + "='" + *value + "' is not an integer");
  }
}

void check_range(const std::string& what, int index, const std::string& size_key, int size) {
  if (size < 1) throw LaunchError("launch: " + size_key + " must be >= 1 (got " + std::to_string(size) + ")");
  if (index < 0 || index >= size) {
    std::ostringstream os;
    os << "launch: " << what << " = " << index << " is outside [0, " << size << ") given by " << size_key;
    throw LaunchError(os.str());
  }
}

WorldInfo discover_launcher(const EnvLookup& env);

}  // namespace

std::string to_string(Launcher launcher) {
  switch (launcher) {
    case Launcher::kSingle: return "single";
    case Launcher::kMpirun: return "mpirun";
    case Launcher::kSlurm: return "srun";
  }
  return "?";
}

EnvLookup process_env() {
  return [](const std::string& key) -> std::optional<std::string> {
    const char* v = std::getenv(key.c_str());
    if (!v) return std::nullopt;
    return std::string(v);
  };
}

EnvLookup map_env(std::map<std::string, std::string> vars) {
  return [vars = std::move(vars)](const std::string& key) -> std::optional<std::string> {
    auto it = vars.find(key);
    if (it == vars.end()) return std::nullopt;
    return it->second;
  };
}

WorldInfo discover_world(const EnvLookup& env) {
  WorldInfo info = discover_launcher(env);
  info.expected_world_size = parse_int(env, "CHIMERA_EXPECT_WORLD_SIZE", 0, false);
  return info;
}

namespace {
WorldInfo discover_launcher(const EnvLookup& env) {
  WorldInfo info;
  if (env("OMPI_COMM_WORLD_SIZE")) {
    info.launcher = Launcher::kMpirun;
    info.world_size = parse_int(env, "OMPI_COMM_WORLD_SIZE", 1, true);
    info.rank = parse_int(env, "OMPI_COMM_WORLD_RANK", 0, true);
    info.local_world_size = parse_int(env, "OMPI_COMM_WORLD_LOCAL_SIZE", 1, false);
    info.local_rank = parse_int(env, "OMPI_COMM_WORLD_LOCAL_RANK", 0, false);
    check_range("OMPI_COMM_WORLD_RANK", info.rank, "OMPI_COMM_WORLD_SIZE", info.world_size);
    check_range("OMPI_COMM_WORLD_LOCAL_RANK", info.local_rank, "OMPI_COMM_WORLD_LOCAL_SIZE",
                info.local_world_size);
    return info;
  }
  if (env("SLURM_NTASKS") || env("SLURM_PROCID")) {
    info.launcher = Launcher::kSlurm;
    info.world_size = parse_int(env, "SLURM_NTASKS", 1, true);
    info.rank = parse_int(env, "SLURM_PROCID", 0, true);
    info.local_rank = parse_int(env, "SLURM_LOCALID", 0, false);
    // SLURM_NTASKS_PER_NODE may be "4(x2)"; the shared-memory split gives the
    // real count later, so only the simple form is read here.
    auto per_node = env("SLURM_NTASKS_PER_NODE");
    info.local_world_size = info.local_rank + 1;
    if (per_node && per_node->find_first_not_of("0123456789") == std::string::npos && !per_node->empty())
      info.local_world_size = std::max(std::stoi(*per_node), info.local_rank + 1);
    check_range("SLURM_PROCID", info.rank, "SLURM_NTASKS", info.world_size);
    return info;
  }
  return info;  // single process
}
}  // namespace

void check_world_consistency(const WorldInfo& expected, int mpi_rank, int mpi_world_size) {
  if (expected.expected_world_size > 0 && mpi_world_size != expected.expected_world_size) {
    std::ostringstream os;
    os << "launch: world size " << mpi_world_size << " (" << to_string(expected.launcher)
       << ") != CHIMERA_EXPECT_WORLD_SIZE=" << expected.expected_world_size << " the job was sized for";
    throw LaunchError(os.str());
  }
  if (expected.launcher == Launcher::kSlurm && mpi_world_size != expected.world_size) {
    std::ostringstream os;
    os << "launch: SLURM_NTASKS=" << expected.world_size << " but MPI sees a world of " << mpi_world_size
       << " process(es) (SLURM_PROCID=" << expected.rank << ", MPI rank " << mpi_rank
       << "): srun started the tasks as independent singletons that would each train alone. "
          "Launch with an MPI-aware srun (e.g. `srun --mpi=pmix`) or with mpirun.";
    throw LaunchError(os.str());
  }
  if (expected.launcher == Launcher::kMpirun &&
      (mpi_world_size != expected.world_size || mpi_rank != expected.rank)) {
    std::ostringstream os;
    os << "launch: OMPI_COMM_WORLD_SIZE=" << expected.world_size << "/OMPI_COMM_WORLD_RANK=" << expected.rank
       << " disagree with MPI (size " << mpi_world_size << ", rank " << mpi_rank
       << "): the program was started by a different MPI than the one it links";
    throw LaunchError(os.str());
  }
  if (expected.launcher == Launcher::kSlurm && mpi_rank != expected.rank) {
    std::ostringstream os;
    os << "launch: SLURM_PROCID=" << expected.rank << " but MPI rank is " << mpi_rank;
    throw LaunchError(os.str());
  }
}

int select_cuda_device(int local_rank, int local_world_size, int visible_devices,
                       const std::optional<std::string>& cuda_visible_devices, bool share_gpus) {
  if (visible_devices <= 0) return -1;
  if (local_world_size <= visible_devices) return local_rank;
  if (share_gpus) return local_rank % visible_devices;
  // Each task sees exactly one GPU: the scheduler bound them (SLURM --gpus-per-task).
  if (visible_devices == 1 && cuda_visible_devices && !cuda_visible_devices->empty()) return 0;
  std::ostringstream os;
  os << "launch: " << local_world_size << " processes on this host but only " << visible_devices
     << " visible GPU(s) (CUDA_VISIBLE_DEVICES=" << cuda_visible_devices.value_or("<unset>")
     << "); start one process per GPU";
  throw LaunchError(os.str());
}

}  // namespace chimera::launch
