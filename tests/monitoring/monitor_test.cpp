// The exporter over real HTTP: serving, port in use, next free port, disabled;
// rank 0's file-SD JSON.
#include "monitoring/monitor.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <sstream>

#include "monitoring/file_sd.h"
#include "tests/monitoring/exposition.h"
#include "tests/monitoring/http_client.h"

namespace chimera::monitoring {
namespace {

using testing::find_value;
using testing::free_port;
using testing::http_get;
using testing::PortHolder;

MonitorOptions options_on(int port) {
  MonitorOptions o;
  o.port = port;
  o.job = "mon-test";
  return o;
}

std::string body(const std::string &response) {
  return response.substr(response.find("\r\n\r\n") + 4);
}

TEST(Monitor, ServesLabelledMetricsOnPortPlusLocalRank) {
  const int base = free_port();
  Monitor monitor(options_on(base - 1), RankInfo{5, 1, 8, "nodeA"},
                  Stage::kTeacher);
  ASSERT_TRUE(monitor.serving());
  EXPECT_EQ(monitor.port(), base) << "port + local_rank";
  EXPECT_EQ(monitor.endpoint(), "127.0.0.1:" + std::to_string(base));
  StepStats s;
  s.loss_total = 1.25;
  s.step_seconds = 0.1;
  monitor.metrics().on_step(s);
  monitor.metrics().on_step(s);
  const std::string response = http_get(base);
  ASSERT_NE(response.find("200 OK"), std::string::npos) << response;
  const std::string text = body(response);
  const std::map<std::string, std::string> labels = {{"job", "mon-test"},
                                                     {"stage", "teacher"},
                                                     {"rank", "5"},
                                                     {"host", "nodeA"}};
  EXPECT_EQ(find_value(text, "chimera_steps_total", labels), 2);
  auto loss = labels;
  loss["component"] = "total";
  EXPECT_EQ(find_value(text, "chimera_loss", loss), 1.25);
  EXPECT_NE(text.find("# TYPE chimera_step_duration_seconds histogram"),
            std::string::npos);
}

TEST(Monitor, PortInUseIsAClearErrorNamingIt) {
  const int port = free_port();
  PortHolder taken(port);
  try {
    Monitor monitor(options_on(port), RankInfo{}, Stage::kDistill);
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error &e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("127.0.0.1:" + std::to_string(port)), std::string::npos)
        << what;
    EXPECT_NE(what.find("monitoring.next_free_port"), std::string::npos)
        << what;
  }
}

TEST(Monitor, NextFreePortSkipsTakenOnesAndAdvertisesTheRealPort) {
  const int port = free_port();
  PortHolder taken(port);
  MonitorOptions o = options_on(port);
  o.next_free_port = true;
  Monitor monitor(o, RankInfo{}, Stage::kCache);
  ASSERT_TRUE(monitor.serving());
  EXPECT_GT(monitor.port(), port);
  EXPECT_LT(monitor.port(), port + 64);
  EXPECT_EQ(monitor.endpoint(), "127.0.0.1:" + std::to_string(monitor.port()));
  EXPECT_NE(http_get(monitor.port()).find("chimera_steps_total"),
            std::string::npos);
}

TEST(Monitor, TwoRanksOnOneHostGetTwoPorts) {
  const int base = free_port();
  MonitorOptions o = options_on(base);
  o.next_free_port =
      true; // base + 1 may be taken by someone else on a busy machine
  Monitor r0(o, RankInfo{0, 0, 2, "h"}, Stage::kTeacher);
  Monitor r1(o, RankInfo{1, 1, 2, "h"}, Stage::kTeacher);
  EXPECT_NE(r0.port(), r1.port());
  EXPECT_NE(http_get(r0.port()).find("rank=\"0\""), std::string::npos);
  EXPECT_NE(http_get(r1.port()).find("rank=\"1\""), std::string::npos);
}

TEST(Monitor, DisabledServesNothingButMetricsStillWork) {
  const int port = free_port();
  MonitorOptions o = options_on(port);
  o.enabled = false;
  Monitor monitor(o, RankInfo{}, Stage::kEval);
  EXPECT_FALSE(monitor.serving());
  EXPECT_EQ(monitor.port(), 0);
  EXPECT_EQ(monitor.endpoint(), "");
  monitor.metrics().on_step(StepStats{});
  monitor.metrics().set_eval_accuracy("Kinaema", "1m_90deg", 800, 0.5);
  EXPECT_EQ(http_get(port), "") << "nothing listens on " << port;
  PortHolder still_free(port); // and the port was never taken
}

TEST(Monitor, WildcardBindAdvertisesHostNameOrOverride) {
  MonitorOptions o = options_on(free_port());
  o.bind = "0.0.0.0";
  Monitor a(o, RankInfo{0, 0, 1, "gpu-node-3"}, Stage::kTeacher);
  EXPECT_EQ(a.endpoint(), "gpu-node-3:" + std::to_string(a.port()));
  o.port = free_port();
  o.advertise_host = "10.0.0.7";
  Monitor b(o, RankInfo{0, 0, 1, "gpu-node-3"}, Stage::kTeacher);
  EXPECT_EQ(b.endpoint(), "10.0.0.7:" + std::to_string(b.port()));
}

std::string read_file(const std::string &path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

TEST(FileSd, RankZeroWritesOneGroupPerServingRank) {
  const std::string path = ::testing::TempDir() + "chimera_sd_test.json";
  std::remove(path.c_str());
  MonitorOptions o = options_on(free_port());
  o.enabled = false;
  o.sd_file = path;
  Monitor rank1(o, RankInfo{1, 1, 3, "h"}, Stage::kDistill);
  rank1.publish_targets({"a:1", "b:2"});
  EXPECT_EQ(read_file(path), "") << "only rank 0 writes";
  Monitor rank0(o, RankInfo{0, 0, 3, "h"}, Stage::kDistill);
  rank0.publish_targets({"node1:9400", "", "node2:9400"});
  EXPECT_EQ(read_file(path),
            "[\n"
            "  {\"targets\": [\"node1:9400\"], \"labels\": {\"job\": "
            "\"mon-test\", \"stage\": \"distill\", \"rank\": \"0\"}},\n"
            "  {\"targets\": [\"node2:9400\"], \"labels\": {\"job\": "
            "\"mon-test\", \"stage\": \"distill\", \"rank\": \"2\"}}\n"
            "]\n");
  std::remove(path.c_str());
}

TEST(FileSd, CleanEndRemovesTheTargetsAndMarksTheRunFinished) {
  const std::string path = ::testing::TempDir() + "chimera_sd_end_test.json";
  std::remove(path.c_str());
  MonitorOptions o = options_on(free_port());
  o.sd_file = path;
  Monitor rank1(o, RankInfo{1, 1, 2, "h"}, Stage::kCache);
  Monitor rank0(o, RankInfo{0, 0, 2, "h"}, Stage::kCache);
  rank0.publish_targets({"h:1", "h:2"});
  ASSERT_NE(read_file(path), "");
  rank1.end_run(RunEnd::kComplete);
  EXPECT_NE(read_file(path), "") << "only rank 0 owns the file";
  rank0.end_run(RunEnd::kComplete);
  std::ifstream gone(path);
  EXPECT_FALSE(gone.good()) << path << " still lists the finished run";
  const std::string served = body(http_get(rank0.port()));
  EXPECT_GT(find_value(served, "chimera_run_finished_timestamp_seconds",
                       {{"job", "mon-test"},
                        {"stage", "cache"},
                        {"rank", "0"},
                        {"host", "h"},
                        {"outcome", "complete"}}),
            1.6e9)
      << served;
  rank0.end_run(RunEnd::kComplete); // a second end (file gone) is quiet
}

TEST(FileSd, RemovingAMissingFileIsFineAnUnremovableOneNamesIt) {
  EXPECT_NO_THROW(remove_file_sd(::testing::TempDir() + "no-such-sd.json"));
  try {
    remove_file_sd("/proc/self/status");
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error &e) {
    EXPECT_NE(std::string(e.what()).find("/proc/self/status"),
              std::string::npos)
        << e.what();
  }
}

TEST(FileSd, EscapesJsonAndNamesAnUnwritablePath) {
  EXPECT_NE(file_sd_json({"h:1"}, "a\"b\\c", "teacher").find("\"a\\\"b\\\\c\""),
            std::string::npos);
  EXPECT_EQ(file_sd_json({}, "j", "teacher"), "[\n]\n");
  try {
    write_file_sd("/nonexistent-dir/sd.json", {"h:1"}, "j", "teacher");
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error &e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent-dir/sd.json"),
              std::string::npos)
        << e.what();
  }
}

} // namespace
} // namespace chimera::monitoring
