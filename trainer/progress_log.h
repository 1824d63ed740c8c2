#pragma once
// Rank 0's view of a training run: one line of at most ~100 columns every `log_every` steps with
// the loss and its components, gradient norm, throughput and ETA (data wait and exposed
// all-reduce when they reach 1 %). On an interactive terminal the line is redrawn in place (a progress bar);
// otherwise, and whenever a launcher (mpirun, srun) started the process — its ranks get a
// pseudo-terminal but their output goes to files — every line is kept, with a timestamp.
// CHIMERA_LOG_FORMAT=plain|bar overrides the choice.
#include <chrono>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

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

struct ProgressOptions {
  std::string stage;  // the line's prefix: teacher | chimera | kinaema | pretrain | ...
  int64_t total_steps = 0;
  int64_t log_every = 1;
  bool enabled = false;    // false on every rank but 0
  double stop_after_s = 0;  // train.max_minutes in seconds (0 = none): the ETA says when the run stops first
  // The loss components the line shows, in this order (empty: every one, by name). The learning
  // rate and the components left out are in the Prometheus metrics.
  std::vector<std::string> shown_components;
};

// True when progress is redrawn in place (see above).
bool progress_bar_wanted();

class ProgressLog {
 public:
  explicit ProgressLog(ProgressOptions options);

  void on_step(const StepReport& report);
  // A line of its own (e.g. a validation point): never inside a redrawn progress line.
  void note(const std::string& line);
  // Prints a closing line (and ends a terminal progress line).
  void finish(const std::string& message);

 private:
  void write_line(const std::string& line);  // a kept line: timestamped unless the bar is on

  ProgressOptions options_;
  bool bar_;
  bool bar_pending_ = false;  // a redrawn line is on screen without its newline
  std::chrono::steady_clock::time_point start_;
  int64_t first_step_ = -1;
  // Sums over the current logging window.
  double window_s_ = 0, window_wait_s_ = 0, window_allreduce_s_ = 0;
  int64_t window_sequences_ = 0;
};

}  // namespace chimera::trainer
