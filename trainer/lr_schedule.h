#pragma once
// Linear warm-up then cosine decay to a floor (the paper's schedule):
//   step < warmup:  lr * (step + 1) / warmup
//   after:          min_lr + (lr - min_lr) * (1 + cos(pi * progress)) / 2,
//                   progress = (step - warmup) / (total - warmup) in [0, 1]
// Steps count optimizer updates from 0.
#include <cstdint>

namespace torch::optim {
class Optimizer;
}

namespace chimera::trainer {

class CosineSchedule {
 public:
  CosineSchedule(double lr, double min_lr, int64_t warmup_steps, int64_t total_steps);

  double at(int64_t step) const;
  // Sets the learning rate of every parameter group of `optimizer` for `step`.
  void apply(torch::optim::Optimizer& optimizer, int64_t step) const;

  int64_t warmup_steps() const { return warmup_steps_; }
  int64_t total_steps() const { return total_steps_; }

 private:
  double lr_;
  double min_lr_;
  int64_t warmup_steps_;
  int64_t total_steps_;
};

}  // namespace chimera::trainer
