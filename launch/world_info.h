#pragma once
// Who am I in the job, read from the launcher's environment (DESIGN.md §7).
// Pure functions of the environment so they can be unit-tested with fake
// variables; World (world.h) applies them to the real process.
#include <functional>
#include <map>
#include <optional>
#include <string>

namespace chimera::launch {

enum class Launcher {
  kSingle,  // plain process: world size 1, no MPI at all
  kMpirun,  // OpenMPI's mpirun / mpiexec (OMPI_COMM_WORLD_*)
  kSlurm,   // srun (SLURM_PROCID / SLURM_NTASKS / SLURM_LOCALID)
};

std::string to_string(Launcher launcher);

struct WorldInfo {
  Launcher launcher = Launcher::kSingle;
  int rank = 0;
  int world_size = 1;
  int local_rank = 0;        // from the launcher; World replaces it with MPI's shared-memory split
  int local_world_size = 1;  // processes on this host
  // MPI is initialized for any launcher but kSingle (mpirun -np 1 included).
  bool needs_mpi() const { return launcher != Launcher::kSingle; }
};

// Reads one environment variable; empty optional when unset.
using EnvLookup = std::function<std::optional<std::string>(const std::string&)>;

// The process environment.
EnvLookup process_env();
// A fake environment for tests.
EnvLookup map_env(std::map<std::string, std::string> vars);

// OMPI_COMM_WORLD_* wins over SLURM_* (mpirun inside an allocation sets both);
// neither means a single process. Throws std::runtime_error on malformed or
// inconsistent values (rank >= size, ...), naming the variable.
WorldInfo discover_world(const EnvLookup& env);

// The "N singletons" check: after MPI_Init, the MPI world must have as many
// ranks as the launcher promised. Under srun, a world size that differs from
// SLURM_NTASKS means the processes did not wire up (wrong --mpi plugin) and
// each one would train alone; refuse with a message that says so.
void check_world_consistency(const WorldInfo& expected, int mpi_rank, int mpi_world_size);

// One process per GPU. `visible_devices` is what CUDA reports after
// CUDA_VISIBLE_DEVICES; -1 means "no GPU, run on CPU". Throws when more
// processes share a host than there are GPUs (unless each sees one, e.g. SLURM
// binds one GPU per task through CUDA_VISIBLE_DEVICES).
int select_cuda_device(int local_rank, int local_world_size, int visible_devices,
                       const std::optional<std::string>& cuda_visible_devices);

}  // namespace chimera::launch
