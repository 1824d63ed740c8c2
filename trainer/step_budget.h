#pragma once
// How many optimizer steps a run takes, derived from the data set size and the
// config: an epoch is one pass over the episodes at the global batch size.
#include <cstdint>

#include "trainer/config/train_config.h"

namespace chimera::trainer {

struct StepBudget {
  int64_t steps_per_epoch = 0;
  int64_t total_steps = 0;
  int64_t warmup_steps = 0;
};

// `episodes` in the training set, `global_batch` sequences per step, `epochs`
// (ignored when `steps` > 0), warm-up in epochs (clamped below the total).
StepBudget make_step_budget(int64_t episodes, int64_t global_batch, int64_t epochs, int64_t steps,
                            double warmup_epochs);

}  // namespace chimera::trainer
