#pragma once
// A wrong launch layout (malformed launcher variables, srun singletons, more
// processes than GPUs, world size != CHIMERA_EXPECT_WORLD_SIZE): a usage
// error, so `main` exits with code 2 (launch/CLUSTER.md), never requeued.
#include <stdexcept>

namespace chimera::launch {

class LaunchError : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

}  // namespace chimera::launch
