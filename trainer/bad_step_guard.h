#pragma once
// Skips optimizer steps whose loss or gradient norm is NaN/Inf and stops the
// run with a clear error after `max_in_a_row` such steps in a row (a single
// bad batch should not kill a weeks-long run; a diverged one should).
#include <cstdint>

namespace chimera::trainer {

class BadStepGuard {
 public:
  explicit BadStepGuard(int64_t max_in_a_row) : max_in_a_row_(max_in_a_row) {}

  // Returns true if the step may be applied; false if it must be skipped.
  // Throws std::runtime_error once `max_in_a_row` bad steps happened in a row.
  bool accept(double loss, double grad_norm, int64_t step);

  int64_t total_bad() const { return total_bad_; }

 private:
  int64_t max_in_a_row_;
  int64_t in_a_row_ = 0;
  int64_t total_bad_ = 0;
};

}  // namespace chimera::trainer
