#pragma once
// Who am I in the job, read from the launcher's environment (DESIGN.md §7).
// Pure functions of the environment so they can be unit-tested with fake
// variables; World (world.h) applies them to the real process.
#include <functional>
#include <map>
#include <optional>
#include <string>

#include "launch/launch_error.h"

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
  int expected_world_size = 0;  // CHIMERA_EXPECT_WORLD_SIZE (set by launch/slurm scripts), 0: unchecked
  // MPI is initialized under mpirun (-np 1 included) and under srun with more than one task.
  bool needs_mpi() const {
    return launcher == Launcher::kMpirun || (launcher == Launcher::kSlurm && world_size > 1);
  }
};

// Reads one environment variable; empty optional when unset.
using EnvLookup = std::function<std::optional<std::string>(const std::string&)>;

// The process environment.
EnvLookup process_env();
// A fake environment for tests.
EnvLookup map_env(std::map<std::string, std::string> vars);

// OMPI_COMM_WORLD_* wins over SLURM_* (mpirun inside an allocation sets both);
// neither means a single process. Throws LaunchError on malformed or
// inconsistent values (rank >= size, ...), naming the variable.
WorldInfo discover_world(const EnvLookup& env);

// The "N singletons" check: after MPI_Init (or without it, for a single
// process), the MPI world must have as many ranks as the launcher promised
// and as CHIMERA_EXPECT_WORLD_SIZE when set. Throws LaunchError. Under srun, a world size that differs from
// SLURM_NTASKS means the processes did not wire up (wrong --mpi plugin) and
// each one would train alone; refuse with a message that says so.
void check_world_consistency(const WorldInfo& expected, int mpi_rank, int mpi_world_size);

// One process per GPU. `visible_devices` is what CUDA reports after
// CUDA_VISIBLE_DEVICES; -1 means "no GPU, run on CPU". Throws when more
// processes share a host than there are GPUs (unless each sees one, e.g. SLURM
// binds one GPU per task through CUDA_VISIBLE_DEVICES) or `share_gpus`
// (CHIMERA_SKIP_GPU_CHECK=1, e.g. MPS on purpose: round-robin).
int select_cuda_device(int local_rank, int local_world_size, int visible_devices,
                       const std::optional<std::string>& cuda_visible_devices, bool share_gpus = false);

}  // namespace chimera::launch
