#pragma once
// Elapsed wall time on the steady clock, in seconds (the progress lines, the stage timers).
#include <chrono>

namespace chimera::common {

inline double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

}  // namespace chimera::common
