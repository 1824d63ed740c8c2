#pragma once
// Rank 0's view of a training run: one line every `log_every` steps with the
// loss components, learning rate, gradient norm, throughput, data wait and ETA.
// On a terminal the line is redrawn in place (a progress bar); in a log file
// every line is kept.
#include <chrono>
#include <cstdint>
#include <map>
#include <string>

namespace chimera::trainer {

struct StepReport {
  int64_t step = 0;  // optimizer steps done, 1-based after the first step
  double loss = 0;
  std::map<std::string, double> components;  // e.g. rpe, mim, dist
  double lr = 0;
  double grad_norm = 0;
  int64_t sequences = 0;  // sequences in this step (global)
  int64_t frames = 0;     // frames in this step (global)
  double data_wait_s = 0;
  double step_s = 0;
  double exposed_allreduce_s = 0;
  int64_t bad_steps = 0;
};

class ProgressLog {
 public:
  // `enabled` is false on every rank but 0.
  ProgressLog(std::string stage, int64_t total_steps, int64_t log_every, bool enabled);

  void on_step(const StepReport& report);
  // Prints a closing line (and ends a terminal progress line).
  void finish(const std::string& message);

 private:
  std::string stage_;
  int64_t total_steps_;
  int64_t log_every_;
  bool enabled_;
  bool tty_;
  std::chrono::steady_clock::time_point start_;
  int64_t first_step_ = -1;
  // Sums over the current logging window.
  double window_s_ = 0, window_wait_s_ = 0, window_allreduce_s_ = 0;
  int64_t window_sequences_ = 0, window_frames_ = 0;
};

}  // namespace chimera::trainer
