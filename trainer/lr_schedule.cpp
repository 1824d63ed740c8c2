#include "trainer/lr_schedule.h"

#include <torch/optim/optimizer.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace chimera::trainer {

CosineSchedule::CosineSchedule(double lr, double min_lr, int64_t warmup_steps, int64_t total_steps)
    : lr_(lr), min_lr_(min_lr), warmup_steps_(warmup_steps), total_steps_(total_steps) {
  if (total_steps <= 0 || warmup_steps < 0 || warmup_steps >= total_steps) {
    throw std::invalid_argument("lr schedule: need 0 <= warm-up steps (" + std::to_string(warmup_steps) +
                                ") < total steps (" + std::to_string(total_steps) + ")");
  }
}

double CosineSchedule::at(int64_t step) const {
  if (step < warmup_steps_) return lr_ * static_cast<double>(step + 1) / static_cast<double>(warmup_steps_);
  const double span = static_cast<double>(std::max<int64_t>(1, total_steps_ - 1 - warmup_steps_));
  const double progress = std::clamp(static_cast<double>(step - warmup_steps_) / span, 0.0, 1.0);
  return min_lr_ + (lr_ - min_lr_) * 0.5 * (1.0 + std::cos(M_PI * progress));
}

void CosineSchedule::apply(torch::optim::Optimizer& optimizer, int64_t step) const {
  const double lr = at(step);
  for (auto& group : optimizer.param_groups()) group.options().set_lr(lr);
}

}  // namespace chimera::trainer
