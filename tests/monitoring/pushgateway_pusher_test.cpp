// A Pushgateway that is down or hangs never stops training: the failure is
// logged once, counted, and the end of the run waits a bounded time.
// (A real Pushgateway receiving pushes: tests/python/test_monitoring_tools.py.)
#include "monitoring/pushgateway_pusher.h"

#include <gtest/gtest.h>
#include <prometheus/registry.h>
#include <prometheus/text_serializer.h>

#include <chrono>
#include <mutex>
#include <thread>
#include <vector>

#include "monitoring/monitor.h"
#include "tests/monitoring/exposition.h"
#include "tests/monitoring/http_client.h"

namespace chimera::monitoring {
namespace {

using Clock = std::chrono::steady_clock;

struct Log {
  std::mutex mutex;
  std::vector<std::string> lines;
  Monitor::Logger logger() {
    return [this](const std::string &line) {
      std::lock_guard<std::mutex> lock(mutex);
      lines.push_back(line);
    };
  }
  std::vector<std::string> snapshot() {
    std::lock_guard<std::mutex> lock(mutex);
    return lines;
  }
};

double failures(Monitor &m) {
  const auto text =
      prometheus::TextSerializer().Serialize(m.metrics().registry()->Collect());
  return testing::find_value(text, "chimera_pushgateway_failures_total");
}

TEST(Pushgateway, UnreachableIsLoggedOnceCountedAndTrainingGoesOn) {
  const int port = testing::free_port(); // nothing listens: connection refused
  MonitorOptions o;
  o.enabled = false;
  o.pushgateway = "127.0.0.1:" + std::to_string(port);
  o.push_every_s = 0.05;
  Log log;
  Monitor monitor(o, RankInfo{}, Stage::kCache, log.logger());
  StepStats s;
  s.loss_total = 1;
  s.step_seconds = 0.01;
  const auto start = Clock::now();
  for (int i = 0; i < 40; ++i) {
    monitor.metrics().on_step(s);
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_LT(Clock::now() - start, std::chrono::seconds(3))
      << "steps never wait on pushes";
  monitor.finish();
  EXPECT_GE(failures(monitor), 3) << "periodic pushes plus the final one";
  const auto lines = log.snapshot();
  ASSERT_EQ(lines.size(), 1u) << "logged once";
  EXPECT_NE(lines[0].find(o.pushgateway), std::string::npos) << lines[0];
  EXPECT_NE(lines[0].find("chimera_pushgateway_failures_total"),
            std::string::npos)
      << lines[0];
  monitor.finish(); // idempotent
}

TEST(Pushgateway, HangingGatewayDelaysTheEndAtMostTheTimeout) {
  const int port = testing::free_port();
  testing::PortHolder silent(
      port); // accepts connections (backlog), never answers
  MonitorOptions o;
  o.enabled = false;
  o.pushgateway = "127.0.0.1:" + std::to_string(port);
  o.push_timeout_s = 0.3;
  Log log;
  const auto start = Clock::now();
  {
    Monitor monitor(o, RankInfo{}, Stage::kTeacher, log.logger());
    monitor.metrics().on_step(StepStats{});
  } // ~Monitor: final push, abandoned after 0.3 s
  EXPECT_LT(Clock::now() - start, std::chrono::seconds(3));
  const auto lines = log.snapshot();
  ASSERT_FALSE(lines.empty());
  EXPECT_NE(lines.back().find("timed out"), std::string::npos) << lines.back();
}

TEST(Pushgateway, AddressWithoutPortIsRejected) {
  auto registry = std::make_shared<prometheus::Registry>();
  PushgatewayPusher::Options o;
  o.address = "gateway.example";
  o.job = "j";
  EXPECT_THROW(PushgatewayPusher(registry, o, {}, {}), std::invalid_argument);
  o.address = "http://gateway.example:";
  EXPECT_THROW(PushgatewayPusher(registry, o, {}, {}), std::invalid_argument);
}

} // namespace
} // namespace chimera::monitoring
