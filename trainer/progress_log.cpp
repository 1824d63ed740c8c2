#include "trainer/progress_log.h"

#include <unistd.h>

#include <cstdio>

namespace chimera::trainer {
namespace {

// printf into a std::string (LibTorch bundles its own fmt headers, which clash
// with the system library, so the trainer stays with the C library).
template <class... Args>
std::string format(const char* pattern, Args... args) {
  char buffer[512];
  std::snprintf(buffer, sizeof(buffer), pattern, args...);
  return buffer;
}

std::string format_duration(double seconds) {
  const auto s = static_cast<long long>(seconds);
  if (s >= 3600) return format("%lldh%02lldm", s / 3600, (s % 3600) / 60);
  if (s >= 60) return format("%lldm%02llds", s / 60, s % 60);
  return format("%llds", s);
}

}  // namespace

ProgressLog::ProgressLog(std::string stage, int64_t total_steps, int64_t log_every, bool enabled)
    : stage_(std::move(stage)),
      total_steps_(total_steps),
      log_every_(log_every),
      enabled_(enabled),
      tty_(isatty(fileno(stdout)) != 0),
      start_(std::chrono::steady_clock::now()) {}

void ProgressLog::on_step(const StepReport& r) {
  if (!enabled_) return;
  if (first_step_ < 0) first_step_ = r.step - 1;
  window_s_ += r.step_s;
  window_wait_s_ += r.data_wait_s;
  window_allreduce_s_ += r.exposed_allreduce_s;
  window_sequences_ += r.sequences;
  window_frames_ += r.frames;
  if (r.step % log_every_ != 0 && r.step != total_steps_) return;

  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  const double per_step = elapsed / static_cast<double>(std::max<int64_t>(1, r.step - first_step_));
  const double eta = per_step * static_cast<double>(total_steps_ - r.step);
  std::string components;
  for (const auto& [name, value] : r.components) components += format(" %s %.4g", name.c_str(), value);
  const double window = std::max(window_s_, 1e-9);
  const std::string bad = r.bad_steps ? format(" bad-steps %lld", static_cast<long long>(r.bad_steps)) : "";
  std::string line = format(
      "[%s] step %lld/%lld loss %.4g (%s) lr %.3g |g| %.3g %.3g seq/s %.4g frames/s data-wait %.0f%% "
      "all-reduce %.0f%%%s eta %s",
      stage_.c_str(), static_cast<long long>(r.step), static_cast<long long>(total_steps_), r.loss,
      components.empty() ? "" : components.substr(1).c_str(), r.lr, r.grad_norm, window_sequences_ / window,
      window_frames_ / window, 100.0 * window_wait_s_ / window, 100.0 * window_allreduce_s_ / window, bad.c_str(),
      format_duration(eta).c_str());
  if (tty_) {
    const double fraction = static_cast<double>(r.step) / static_cast<double>(std::max<int64_t>(1, total_steps_));
    const int filled = static_cast<int>(20 * fraction);
    std::fprintf(stdout, "\r\033[K[%s%s] %s", std::string(filled, '#').c_str(), std::string(20 - filled, '.').c_str(),
                 line.c_str());
  } else {
    std::fprintf(stdout, "%s\n", line.c_str());
  }
  std::fflush(stdout);
  window_s_ = window_wait_s_ = window_allreduce_s_ = 0;
  window_sequences_ = window_frames_ = 0;
}

void ProgressLog::finish(const std::string& message) {
  if (!enabled_) return;
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  std::fprintf(stdout, "%s[%s] %s (%s)\n", tty_ ? "\n" : "", stage_.c_str(), message.c_str(),
               format_duration(elapsed).c_str());
  std::fflush(stdout);
}

}  // namespace chimera::trainer
