#pragma once
// Whether MPI calls are allowed now: MPI is initialized and not yet finalized. Destructors and
// watchdog threads ask before they free communicators or query peers, since they may run
// after MPI_Finalize (static teardown) or in a process that never started MPI.
#include <mpi.h>

namespace chimera::launch {

inline bool mpi_usable() {
  int initialized = 0, finalized = 0;
  MPI_Initialized(&initialized);
  MPI_Finalized(&finalized);
  return initialized && !finalized;
}

}  // namespace chimera::launch
