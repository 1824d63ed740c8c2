#pragma once
// The one way to do rank-0-only side effects (DESIGN.md §8): printing the
// resolved config, writing checkpoints, manifests, reports. At world size 1
// the function simply runs.
#include <functional>

#include "launch/communicator.h"

namespace chimera::launch {

// Runs `fn` on rank 0 only; not collective (no communication).
void rank_zero_only(const Communicator& comm, const std::function<void()>& fn);
// Same, with the rank taken from World::get().
void rank_zero_only(const std::function<void()>& fn);

// Collective: rank 0 runs `fn`, then every rank learns whether it succeeded.
// A failure on rank 0 is re-thrown there and thrown as a std::runtime_error
// ("rank 0 failed: ...") on the others, so they stop instead of waiting for
// rank 0 in the next collective. Use it for side effects later steps rely on
// (a checkpoint that must exist before the others go on).
void rank_zero_checked(Communicator& comm, const std::function<void()>& fn);

}  // namespace chimera::launch
