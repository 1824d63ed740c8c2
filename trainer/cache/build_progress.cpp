#include "trainer/cache/build_progress.h"

#include <unistd.h>

#include <algorithm>
#include <cstdio>

namespace chimera::trainer::cache {
namespace {

std::string duration(double seconds) {
  char text[32];
  const auto s = static_cast<long long>(seconds);
  if (s >= 3600) {
    std::snprintf(text, sizeof(text), "%lldh%02lldm", s / 3600, (s % 3600) / 60);
  } else if (s >= 60) {
    std::snprintf(text, sizeof(text), "%lldm%02llds", s / 60, s % 60);
  } else {
    std::snprintf(text, sizeof(text), "%llds", s);
  }
  return text;
}

}  // namespace

BuildProgress::BuildProgress(int64_t total_targets, int64_t already_done, int rank, int world, bool enabled)
    : total_(total_targets),
      done_(already_done),
      resumed_(already_done),
      rank_(rank),
      world_(world),
      enabled_(enabled),
      tty_(isatty(fileno(stdout)) != 0),
      start_(std::chrono::steady_clock::now()),
      last_print_(start_) {}

double BuildProgress::rate() const {
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  return static_cast<double>(done_ - resumed_) / std::max(elapsed, 1e-9);
}

void BuildProgress::add(int64_t targets, int64_t episodes_done, int64_t episodes_total) {
  done_ += targets;
  if (!enabled_) return;
  const auto now = std::chrono::steady_clock::now();
  const bool last = done_ >= total_;
  if (tty_ && !last && std::chrono::duration<double>(now - last_print_).count() < 0.2) return;
  last_print_ = now;
  const double r = rate();
  const double eta = r > 0 ? static_cast<double>(total_ - done_) / r : 0.0;
  const double fraction = total_ > 0 ? static_cast<double>(done_) / static_cast<double>(total_) : 1.0;
  const int filled = static_cast<int>(20 * fraction);
  char line[256];
  std::snprintf(line, sizeof(line), "[build-cache] [%s%s] targets %lld/%lld episodes %lld/%lld (rank %d of %d) %.4g targets/s eta %s",
                std::string(filled, '#').c_str(), std::string(20 - filled, '.').c_str(),
                static_cast<long long>(done_), static_cast<long long>(total_), static_cast<long long>(episodes_done),
                static_cast<long long>(episodes_total), rank_, world_, r, duration(eta).c_str());
  std::fprintf(stdout, tty_ ? "\r\033[K%s" : "%s\n", line);
  std::fflush(stdout);
}

void BuildProgress::finish(const std::string& message) {
  if (!enabled_) return;
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  std::fprintf(stdout, "%s[build-cache] %s (%s)\n", tty_ ? "\n" : "", message.c_str(), duration(elapsed).c_str());
  std::fflush(stdout);
}

}  // namespace chimera::trainer::cache
