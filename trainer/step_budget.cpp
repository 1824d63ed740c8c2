#include "trainer/step_budget.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace chimera::trainer {

StepBudget make_step_budget(int64_t episodes, int64_t global_batch, int64_t epochs, int64_t steps,
                            double warmup_epochs) {
  if (episodes <= 0) throw std::runtime_error("the training set has no episodes");
  StepBudget budget;
  budget.steps_per_epoch = std::max<int64_t>(1, (episodes + global_batch - 1) / global_batch);
  budget.total_steps = steps > 0 ? steps : epochs * budget.steps_per_epoch;
  const auto warmup = static_cast<int64_t>(std::llround(warmup_epochs * static_cast<double>(budget.steps_per_epoch)));
  budget.warmup_steps = std::clamp<int64_t>(warmup, 0, budget.total_steps - 1);
  return budget;
}

}  // namespace chimera::trainer
