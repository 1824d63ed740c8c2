// process_* metrics from /proc/self: the values move with what the process does.
#include "monitoring/process_metrics.h"

#include <gtest/gtest.h>
#include <prometheus/registry.h>
#include <prometheus/text_serializer.h>
#include <sys/resource.h>

#include <chrono>
#include <cstdio>
#include <ctime>
#include <vector>

#include "tests/monitoring/exposition.h"

namespace chimera::monitoring {
namespace {

const std::map<std::string, std::string> kLabels = {
    {"job", "run1"}, {"stage", "eval"}, {"rank", "2"}, {"host", "node7"}};

TEST(ProcessMetrics, ResidentMemoryFollowsWhatTheProcessTouches) {
  prometheus::Registry registry;
  ProcessMetrics process(registry, kLabels);
  const double before = process.resident_bytes();
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  EXPECT_GT(before, 1 << 20);
  EXPECT_LE(before, 2.0 * usage.ru_maxrss * 1024);  // ru_maxrss is the peak, in KiB
  std::vector<char> block(256 << 20, 1);            // 256 MiB, every page written
  process.refresh();
  EXPECT_GT(process.resident_bytes(), before + (200 << 20));
  EXPECT_EQ(block[12345], 1);
}

TEST(ProcessMetrics, OpenFilesAndCpuTimeMove) {
  prometheus::Registry registry;
  ProcessMetrics process(registry, kLabels);
  const double fds = process.open_fds(), cpu = process.cpu_seconds();
  std::FILE* f = std::tmpfile();
  ASSERT_NE(f, nullptr);
  process.refresh();
  EXPECT_EQ(process.open_fds(), fds + 1);
  std::fclose(f);
  // 0.3 s of this process's CPU time (clock ticks are 10 ms), however loaded the machine: a
  // wall-clock spin gets less CPU when other tests share the cores.
  volatile double x = 0;
  const std::clock_t start = std::clock();
  const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while (std::clock() - start < CLOCKS_PER_SEC * 3 / 10 && std::chrono::steady_clock::now() < give_up) x = x + 1;
  process.refresh();
  EXPECT_GT(process.cpu_seconds(), cpu + 0.2);
  EXPECT_EQ(process.open_fds(), fds);
}

TEST(ProcessMetrics, ExportsTheStandardNamesWithTheRunLabels) {
  prometheus::Registry registry;
  ProcessMetrics process(registry, kLabels);
  const std::string text = prometheus::TextSerializer().Serialize(registry.Collect());
  for (const char* name : {"process_cpu_seconds_total", "process_resident_memory_bytes", "process_virtual_memory_bytes",
                           "process_start_time_seconds", "process_open_fds", "process_max_fds", "process_threads"})
    EXPECT_TRUE(testing::has_series(text, name, kLabels)) << name << "\n" << text;
  // Started within the last hour (this test binary), in seconds since the epoch.
  const double start = testing::find_value(text, "process_start_time_seconds", kLabels);
  const double now = std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
  EXPECT_GT(start, now - 3600);
  EXPECT_LE(start, now + 1);
  EXPECT_GE(testing::find_value(text, "process_threads", kLabels), 1);
}

}  // namespace
}  // namespace chimera::monitoring
