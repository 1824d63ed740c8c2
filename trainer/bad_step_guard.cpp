#include "trainer/bad_step_guard.h"

#include <cmath>
#include <stdexcept>
#include <string>

namespace chimera::trainer {

bool BadStepGuard::accept(double loss, double grad_norm, int64_t step) {
  if (std::isfinite(loss) && std::isfinite(grad_norm)) {
    in_a_row_ = 0;
    return true;
  }
  ++in_a_row_;
  ++total_bad_;
  if (in_a_row_ >= max_in_a_row_) {
    throw std::runtime_error("training diverged: " + std::to_string(in_a_row_) +
                             " steps in a row with a non-finite loss or gradient (last at step " +
                             std::to_string(step) + ", loss " + std::to_string(loss) +
                             "); see train.max_bad_steps");
  }
  return false;
}

}  // namespace chimera::trainer
