#include "trainer/bench/step_profiler.h"

#include <torch/csrc/autograd/profiler_kineto.h>
#include <torch/cuda.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <map>
#include <set>
#include <sstream>
#include <utility>
#include <vector>

namespace chimera::bench {
namespace {

namespace prof = torch::profiler::impl;

struct Totals {
  double ns = 0;
  int64_t calls = 0;
};

// Total length of the union of [start, end) intervals.
double union_ns(std::vector<std::pair<uint64_t, uint64_t>> spans) {
  std::sort(spans.begin(), spans.end());
  double total = 0;
  uint64_t cur_start = 0, cur_end = 0;
  bool open = false;
  for (const auto& [s, e] : spans) {
    if (open && s <= cur_end) {
      cur_end = std::max(cur_end, e);
      continue;
    }
    if (open) total += static_cast<double>(cur_end - cur_start);
    cur_start = s;
    cur_end = e;
    open = true;
  }
  if (open) total += static_cast<double>(cur_end - cur_start);
  return total;
}

// The summary's name for an op or kernel: long ones (templated CUDA kernels run to hundreds of
// characters) keep their first 77 and end in "...", and ops that share that form are one entry.
constexpr size_t kSummaryNameMax = 80;
std::string summary_name(const std::string& name) {
  if (name.size() <= kSummaryNameMax) return name;
  return name.substr(0, kSummaryNameMax - 3) + "...";
}

}  // namespace

void profile_step(const std::string& dir, const std::string& name, const c10::Device& device,
                  const std::function<void()>& fn, Record& record) {
  std::filesystem::create_directories(dir);
  const bool cuda = device.is_cuda();
  std::set<prof::ActivityType> activities = {prof::ActivityType::CPU};
  if (cuda) activities.insert(prof::ActivityType::CUDA);
  const prof::ProfilerConfig config(prof::ProfilerState::KINETO);
  torch::autograd::profiler::prepareProfiler(config, activities);
  if (cuda) torch::cuda::synchronize(device.index());
  torch::autograd::profiler::enableProfiler(config, activities);
  const auto t0 = std::chrono::steady_clock::now();
  fn();
  if (cuda) torch::cuda::synchronize(device.index());
  const double wall_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  const auto result = torch::autograd::profiler::disableProfiler();

  // Kernels on the device (CUDA), else ops on the host (inclusive: nested ops count in both).
  const auto wanted = cuda ? c10::DeviceType::CUDA : c10::DeviceType::CPU;
  std::map<std::string, Totals> by_name;
  std::vector<std::pair<uint64_t, uint64_t>> spans;
  for (const auto& e : result->events()) {
    if (e.deviceType() != wanted) continue;
    auto& t = by_name[summary_name(e.name())];
    t.ns += static_cast<double>(e.durationNs());
    ++t.calls;
    if (cuda) spans.emplace_back(e.startNs(), e.endNs());
  }
  std::vector<std::pair<std::string, Totals>> top(by_name.begin(), by_name.end());
  std::sort(top.begin(), top.end(), [](const auto& a, const auto& b) { return a.second.ns > b.second.ns; });
  std::ostringstream summary;
  for (size_t i = 0; i < top.size() && i < 12; ++i) {
    if (i) summary << "; ";
    summary.precision(3);
    summary << std::fixed << top[i].second.ns * 1e-6 << " " << top[i].second.calls << " " << top[i].first;
  }
  const std::string trace = (std::filesystem::path(dir) / (name + ".json")).string();
  result->save(trace);
  record.set("profile_trace", trace).set("profile_wall_ms", wall_ms).set("profile_top", summary.str());
  if (cuda) {
    const double busy_ms = union_ns(spans) * 1e-6;
    record.set("profile_gpu_busy_ms", busy_ms)
        .set("profile_gpu_busy_fraction", wall_ms > 0 ? busy_ms / wall_ms : 0.0)
        .set("profile_kernels", static_cast<int64_t>(spans.size()));
  }
}

}  // namespace chimera::bench
