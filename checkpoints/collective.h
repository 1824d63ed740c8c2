#pragma once
// The only thing checkpoints/ needs from the process group: who am I, how many
// are we, and an "agree" step. checkpoints/ must not depend on launch/, so the
// training loop passes these in (launch/ implements `agree` as an all-reduce).
#include <functional>

namespace chimera::checkpoints {

struct Collective {
  int rank = 0;
  int world_size = 1;
  // Barrier + agreement: blocks until every rank has called it, returns true iff
  // every rank passed ok=true (MPI_Allreduce with MPI_LAND, or an all-reduce MIN
  // of 0/1 over the CPU group). Every rank calls it the same number of times, in
  // the same order; a rank that failed locally still calls it (with false), so a
  // failure on one rank never leaves the others waiting. Unset = single process.
  std::function<bool(bool ok)> agree;

  bool all(bool ok) const { return agree ? agree(ok) : ok; }
  bool is_root() const { return rank == 0; }
};

}  // namespace chimera::checkpoints
