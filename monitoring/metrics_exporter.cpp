#include "monitoring/metrics_exporter.h"

#include <prometheus/registry.h>
#include <prometheus/text_serializer.h>

#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>

namespace chimera::monitoring {
namespace {

std::string display(const std::string &bind, int port) {
  const bool ipv6 = bind.find(':') != std::string::npos && bind.front() != '[';
  return (ipv6 ? "[" + bind + "]" : bind) + ":" + std::to_string(port);
}

// A listening socket on bind:port, or -1 with errno-like text in *error.
int listen_on(const std::string &bind, int port, std::string *error) {
  std::string host = bind;
  if (host.size() > 2 && host.front() == '[' && host.back() == ']')
    host = host.substr(1, host.size() - 2);
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  hints.ai_flags = AI_PASSIVE | AI_NUMERICSERV;
  addrinfo *found = nullptr;
  const int rc = ::getaddrinfo(host.empty() ? nullptr : host.c_str(),
                               std::to_string(port).c_str(), &hints, &found);
  if (rc != 0) {
    *error =
        std::string("cannot resolve the bind address: ") + ::gai_strerror(rc);
    return -1;
  }
  int fd = -1;
  for (addrinfo *a = found; a && fd < 0; a = a->ai_next) {
    fd = ::socket(a->ai_family, a->ai_socktype | SOCK_CLOEXEC, a->ai_protocol);
    if (fd < 0)
      continue;
    const int one = 1;
    // Lets a restarted rank rebind at once (old connections in TIME_WAIT);
    // Linux still refuses a port that another socket listens on.
    ::setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));
    if (::bind(fd, a->ai_addr, a->ai_addrlen) != 0 || ::listen(fd, 64) != 0) {
      *error = std::strerror(errno);
      ::close(fd);
      fd = -1;
    }
  }
  ::freeaddrinfo(found);
  return fd;
}

void send_all(int fd, const std::string &data) {
  size_t off = 0;
  while (off < data.size()) {
    const ssize_t n =
        ::send(fd, data.data() + off, data.size() - off, MSG_NOSIGNAL);
    if (n <= 0)
      return; // the scraper went away: nothing to do
    off += static_cast<size_t>(n);
  }
}

std::string response(const std::string &status, const std::string &type,
                     const std::string &body, bool head) {
  std::string r = "HTTP/1.0 " + status + "\r\nContent-Type: " + type +
                  "\r\nContent-Length: " + std::to_string(body.size()) +
                  "\r\nConnection: close\r\n\r\n";
  return head ? r : r + body;
}

} // namespace

MetricsExporter::MetricsExporter(std::shared_ptr<prometheus::Registry> registry,
                                 const std::string &bind, int port,
                                 bool next_free_port, double client_timeout_s,
                                 std::function<void()> before_collect)
    : registry_(std::move(registry)), before_collect_(std::move(before_collect)), bind_(bind),
      client_timeout_s_(client_timeout_s) {
  if (!registry_)
    throw std::invalid_argument("MetricsExporter: null registry");
  if (port < 1 || port > 65535)
    throw std::runtime_error("monitoring: cannot serve /metrics on " +
                             display(bind, port) +
                             ": port out of range 1..65535");
  const int last =
      next_free_port ? std::min(65535, port + kPortSearch - 1) : port;
  std::string error;
  for (int p = port; p <= last && listen_fd_ < 0; ++p) {
    listen_fd_ = listen_on(bind, p, &error);
    if (listen_fd_ >= 0)
      port_ = p;
  }
  if (listen_fd_ < 0) {
    std::string what =
        "monitoring: cannot serve /metrics on " + display(bind, port);
    if (next_free_port)
      what += " (nor on the next " + std::to_string(last - port) + " ports)";
    what += ": " + error +
            "; set monitoring.port, or monitoring.next_free_port=true";
    throw std::runtime_error(what);
  }
  if (::pipe2(wake_fd_, O_CLOEXEC) != 0) {
    ::close(listen_fd_);
    throw std::runtime_error(std::string("monitoring: pipe: ") +
                             std::strerror(errno));
  }
  thread_ = std::thread([this] { serve(); });
}

MetricsExporter::~MetricsExporter() {
  const char byte = 0;
  while (::write(wake_fd_[1], &byte, 1) < 0 && errno == EINTR) {
  }
  if (thread_.joinable())
    thread_.join();
  ::close(listen_fd_);
  ::close(wake_fd_[0]);
  ::close(wake_fd_[1]);
}

struct MetricsExporter::Client {
  std::thread thread;
  std::shared_ptr<std::atomic<bool>> done;
};

void MetricsExporter::serve() {
  std::vector<Client> clients;
  const auto reap = [&clients](bool all) {
    for (auto it = clients.begin(); it != clients.end();) {
      if (all || it->done->load()) {
        it->thread.join();
        it = clients.erase(it);
      } else {
        ++it;
      }
    }
  };
  for (;;) {
    pollfd fds[2] = {{listen_fd_, POLLIN, 0}, {wake_fd_[0], POLLIN, 0}};
    if (::poll(fds, 2, -1) < 0) {
      if (errno == EINTR)
        continue;
      break;
    }
    if (fds[1].revents)
      break;
    if (!(fds[0].revents & POLLIN))
      continue;
    const int client = ::accept4(listen_fd_, nullptr, nullptr, SOCK_CLOEXEC);
    if (client < 0)
      continue;
    reap(false);
    if (static_cast<int>(clients.size()) >= kMaxClients) {
      ::close(client); // every slot held: Prometheus retries at its next interval
      continue;
    }
    auto done = std::make_shared<std::atomic<bool>>(false);
    clients.push_back({std::thread([this, client, done] {
                         handle(client);
                         ::close(client);
                         done->store(true);
                       }),
                       done});
  }
  reap(true); // each ends within its client timeout
}

void MetricsExporter::handle(int client) {
  // A stuck client holds only its own thread, and only this long.
  const auto micros = static_cast<long>(client_timeout_s_ * 1e6);
  timeval timeout{micros / 1000000, micros % 1000000};
  ::setsockopt(client, SOL_SOCKET, SO_RCVTIMEO, &timeout, sizeof(timeout));
  ::setsockopt(client, SOL_SOCKET, SO_SNDTIMEO, &timeout, sizeof(timeout));
  std::string request;
  char buf[2048];
  while (request.find("\r\n\r\n") == std::string::npos &&
         request.size() < 16384) {
    const ssize_t n = ::recv(client, buf, sizeof(buf), 0);
    if (n <= 0)
      break;
    request.append(buf, static_cast<size_t>(n));
  }
  const size_t sp1 = request.find(' ');
  const size_t sp2 =
      sp1 == std::string::npos ? sp1 : request.find(' ', sp1 + 1);
  if (sp2 == std::string::npos)
    return;
  const std::string method = request.substr(0, sp1);
  std::string path = request.substr(sp1 + 1, sp2 - sp1 - 1);
  path = path.substr(0, path.find('?'));
  const bool head = method == "HEAD";
  if (method != "GET" && !head) {
    send_all(client, response("405 Method Not Allowed", "text/plain",
                              "GET /metrics\n", false));
  } else if (path == "/metrics") {
    if (before_collect_)
      before_collect_();
    const std::string body =
        prometheus::TextSerializer().Serialize(registry_->Collect());
    send_all(client,
             response("200 OK", "text/plain; version=0.0.4; charset=utf-8",
                      body, head));
    ++scrapes_;
  } else if (path == "/") {
    send_all(
        client,
        response(
            "200 OK", "text/html",
            "<html><body><a href=\"/metrics\">/metrics</a></body></html>\n",
            head));
  } else {
    send_all(client, response("404 Not Found", "text/plain",
                              "only /metrics here\n", head));
  }
}

} // namespace chimera::monitoring
