// MetricsExporter (monitoring/metrics_exporter.h) under clients that connect and say nothing:
// a scrape is answered while they are still connected (they hold only their own threads), and
// beyond kMaxClients connections the extra ones are closed at once, the server serving again as
// soon as a slot is free.
#include "monitoring/metrics_exporter.h"

#include <gtest/gtest.h>
#include <poll.h>
#include <prometheus/counter.h>
#include <prometheus/registry.h>

#include <chrono>
#include <csignal>
#include <thread>
#include <vector>

#include "tests/monitoring/http_client.h"

namespace chimera::monitoring {
namespace {

std::shared_ptr<prometheus::Registry> registry_with_a_counter() {
  auto registry = std::make_shared<prometheus::Registry>();
  prometheus::BuildCounter().Name("chimera_test_total").Help("a counter").Register(*registry).Add({}).Increment();
  return registry;
}

// `n` connections to the port that send nothing.
std::vector<int> idle_clients(int port, int n) {
  std::vector<int> fds;
  for (int i = 0; i < n; ++i) {
    const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = htons(static_cast<uint16_t>(port));
    EXPECT_EQ(::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a)), 0);
    fds.push_back(fd);
  }
  return fds;
}

// Nothing to read and no hang-up: the server still holds the connection open.
bool still_open(int fd) {
  pollfd p{fd, POLLIN, 0};
  return ::poll(&p, 1, 0) == 0;
}

TEST(MetricsExporter, IdleClientsDoNotDelayAScrape) {
  MetricsExporter exporter(registry_with_a_counter(), "127.0.0.1", testing::free_port(), true,
                           /*client_timeout_s=*/60);
  const auto idle = idle_clients(exporter.port(), 5);
  const std::string response = testing::http_get(exporter.port());
  EXPECT_NE(response.find("200 OK"), std::string::npos) << response;
  EXPECT_NE(response.find("chimera_test_total 1"), std::string::npos) << response;
  // A one-at-a-time server answers only after timing out each idle client (60 s here) first.
  for (int fd : idle) EXPECT_TRUE(still_open(fd)) << "the server gave up an idle client before answering";
  for (int fd : idle) ::close(fd);
}

TEST(MetricsExporter, ConnectionsBeyondTheLimitAreClosedAndTheServerRecovers) {
  MetricsExporter exporter(registry_with_a_counter(), "127.0.0.1", testing::free_port(), true,
                           /*client_timeout_s=*/60);
  std::signal(SIGPIPE, SIG_IGN);  // the refused connection may be reset under the test's request
  auto idle = idle_clients(exporter.port(), MetricsExporter::kMaxClients);
  // Every slot is held (once the accept loop has seen them all): the extra connection is closed unanswered.
  std::string refused = "not tried";
  for (int attempt = 0; attempt < 100 && !refused.empty(); ++attempt) {
    refused = testing::http_get(exporter.port());
    if (!refused.empty()) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  EXPECT_EQ(refused, "");
  for (int fd : idle) ::close(fd);  // the handlers see EOF and end
  std::string served;
  for (int attempt = 0; attempt < 100 && served.find("200 OK") == std::string::npos; ++attempt) {
    served = testing::http_get(exporter.port());
    if (served.find("200 OK") == std::string::npos) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  EXPECT_NE(served.find("chimera_test_total 1"), std::string::npos) << served;
}

}  // namespace
}  // namespace chimera::monitoring
