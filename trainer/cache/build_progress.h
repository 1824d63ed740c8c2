#pragma once
// The builder's progress line (rank 0): targets done of this rank's total, the
// rate (targets/s, measured on what this run computed, not on resumed chunks)
// and the ETA. Redrawn in place on a terminal, one line per update in a log.
#include <chrono>
#include <cstdint>
#include <string>

namespace chimera::trainer::cache {

class BuildProgress {
 public:
  BuildProgress(int64_t total_targets, int64_t already_done, int rank, int world, bool enabled);
  void add(int64_t targets, int64_t episodes_done, int64_t episodes_total);
  void finish(const std::string& message);
  double rate() const;  // targets/s of this run

 private:
  int64_t total_, done_, resumed_;
  int rank_, world_;
  bool enabled_, tty_;
  std::chrono::steady_clock::time_point start_, last_print_;
};

}  // namespace chimera::trainer::cache
