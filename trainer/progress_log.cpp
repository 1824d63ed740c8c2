#include "trainer/progress_log.h"

#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>

#include "launch/world_info.h"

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

std::string wall_clock() {
  const std::time_t now = std::time(nullptr);
  std::tm local{};
  localtime_r(&now, &local);
  char text[16];
  std::strftime(text, sizeof text, "%H:%M:%S", &local);
  return text;
}

bool launched_by_a_launcher() {
  try {
    return launch::discover_world(launch::process_env()).launcher != launch::Launcher::kSingle;
  } catch (const launch::LaunchError&) {
    return true;  // a launcher's variables, malformed (World::init reports them)
  }
}

}  // namespace

bool progress_bar_wanted() {
  if (const char* forced = std::getenv("CHIMERA_LOG_FORMAT")) {
    if (std::strcmp(forced, "bar") == 0) return true;
    if (std::strcmp(forced, "plain") == 0) return false;
  }
  return isatty(fileno(stdout)) != 0 && !launched_by_a_launcher();
}

ProgressLog::ProgressLog(ProgressOptions options)
    : options_(std::move(options)), bar_(progress_bar_wanted()), start_(std::chrono::steady_clock::now()) {}

void ProgressLog::on_step(const StepReport& r) {
  if (!options_.enabled) return;
  if (first_step_ < 0) first_step_ = r.step - 1;
  window_s_ += r.step_s;
  window_wait_s_ += r.data_wait_s;
  window_allreduce_s_ += r.exposed_allreduce_s;
  window_sequences_ += r.sequences;
  if (r.step % options_.log_every != 0 && r.step != options_.total_steps) return;

  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  const double per_step = elapsed / static_cast<double>(std::max<int64_t>(1, r.step - first_step_));
  const double eta = per_step * static_cast<double>(options_.total_steps - r.step);
  std::string eta_text = format_duration(eta);
  if (options_.stop_after_s > 0 && options_.stop_after_s - elapsed < eta) {  // train.max_minutes ends it first
    eta_text = format_duration(std::max(0.0, options_.stop_after_s - elapsed)) + " (stop)";
  }
  std::string components;
  if (options_.shown_components.empty()) {
    for (const auto& [name, value] : r.components) components += format(" %s %.3g", name.c_str(), value);
  } else {
    for (const auto& name : options_.shown_components) {
      const auto it = r.components.find(name);
      if (it != r.components.end()) components += format(" %s %.3g", name.c_str(), it->second);
    }
  }
  const double window = std::max(window_s_, 1e-9);
  std::string extras;
  const double wait = 100.0 * window_wait_s_ / window, allreduce = 100.0 * window_allreduce_s_ / window;
  if (wait >= 1) extras += format(" wait %.0f%%", wait);
  if (allreduce >= 1) extras += format(" ar %.0f%%", allreduce);
  if (r.bad_steps) extras += format(" bad %lld", static_cast<long long>(r.bad_steps));
  const double per_s = window_sequences_ / window;
  const std::string rate = per_s < 1000 ? format("%.3g", per_s) : format("%.0f", per_s);
  const std::string line =
      format("[%s] step %lld/%lld loss %.3g (%s) |g| %.3g %s seq/s%s eta %s", options_.stage.c_str(),
             static_cast<long long>(r.step), static_cast<long long>(options_.total_steps), r.loss,
             components.empty() ? "" : components.substr(1).c_str(), r.grad_norm, rate.c_str(), extras.c_str(),
             eta_text.c_str());
  if (bar_) {
    const double fraction =
        static_cast<double>(r.step) / static_cast<double>(std::max<int64_t>(1, options_.total_steps));
    const int filled = static_cast<int>(20 * fraction);
    std::fprintf(stdout, "\r\033[K[%s%s] %s", std::string(filled, '#').c_str(), std::string(20 - filled, '.').c_str(),
                 line.c_str());
    std::fflush(stdout);
    bar_pending_ = true;
  } else {
    write_line(line);
  }
  window_s_ = window_wait_s_ = window_allreduce_s_ = 0;
  window_sequences_ = 0;
}

void ProgressLog::write_line(const std::string& line) {
  if (bar_pending_) std::fputc('\n', stdout);
  bar_pending_ = false;
  if (bar_) {
    std::fprintf(stdout, "%s\n", line.c_str());
  } else {
    std::fprintf(stdout, "%s %s\n", wall_clock().c_str(), line.c_str());
  }
  std::fflush(stdout);
}

void ProgressLog::note(const std::string& line) {
  if (options_.enabled) write_line(line);
}

void ProgressLog::finish(const std::string& message) {
  if (!options_.enabled) return;
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  write_line("[" + options_.stage + "] " + message + " (" + format_duration(elapsed) + ")");
}

}  // namespace chimera::trainer
