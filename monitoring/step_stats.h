#pragma once
// What a training loop reports after each optimizer step (one rank's view).
#include <cstdint>
#include <optional>

namespace chimera::monitoring {

struct StepStats {
  int64_t samples = 0; // episodes consumed by this rank in this step
  int64_t frames =
      0; // frames processed by this rank (throughput = frames / step_seconds)
  // Loss components of this step; unset ones are not exported (a teacher has no
  // `dist`, a student no `mim`). A non-finite value is exported as is and makes
  // the step bad.
  double loss_total = 0;
  std::optional<double> loss_rpe;
  std::optional<double> loss_mim;
  std::optional<double> loss_dist;
  double learning_rate = 0;
  double grad_norm = 0;    // global norm before clipping
  double step_seconds = 0; // wall time of the whole step, data wait included
  double data_wait_seconds = 0; // time blocked waiting for the next batch
  double allreduce_exposed_seconds =
      0; // all-reduce time not hidden behind backward
  std::optional<double>
      mfu; // model FLOP utilization in [0, 1], where the loop knows it
  bool skipped =
      false; // the loop skipped the update (e.g. non-finite gradients)
};

} // namespace chimera::monitoring
