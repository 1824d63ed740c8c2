#pragma once
// Test helpers: a free loopback port and a minimal blocking HTTP GET, so the
// exporter tests need neither curl nor a client library.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <stdexcept>
#include <string>

namespace chimera::monitoring::testing {

// A port the kernel just handed out on 127.0.0.1 (free unless raced).
inline int free_port() {
  int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = 0;
  socklen_t len = sizeof(a);
  if (::bind(fd, reinterpret_cast<sockaddr *>(&a), sizeof(a)) != 0 ||
      ::getsockname(fd, reinterpret_cast<sockaddr *>(&a), &len) != 0) {
    ::close(fd);
    throw std::runtime_error("free_port: bind failed");
  }
  const int port = ntohs(a.sin_port);
  ::close(fd);
  return port;
}

// Holds a listening socket on 127.0.0.1:port for the scope (a "port in use").
class PortHolder {
public:
  explicit PortHolder(int port) : fd_(::socket(AF_INET, SOCK_STREAM, 0)) {
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = htons(static_cast<uint16_t>(port));
    if (::bind(fd_, reinterpret_cast<sockaddr *>(&a), sizeof(a)) != 0 ||
        ::listen(fd_, 4) != 0)
      throw std::runtime_error("PortHolder: cannot hold port " +
                               std::to_string(port));
  }
  ~PortHolder() { ::close(fd_); }
  PortHolder(const PortHolder &) = delete;
  PortHolder &operator=(const PortHolder &) = delete;

private:
  int fd_;
};

// GET http://127.0.0.1:port/path; returns the whole response (status line,
// headers, body), or "" when nothing accepts the connection.
inline std::string http_get(int port, const std::string &path = "/metrics") {
  int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = htons(static_cast<uint16_t>(port));
  if (::connect(fd, reinterpret_cast<sockaddr *>(&a), sizeof(a)) != 0) {
    ::close(fd);
    return "";
  }
  const std::string req =
      "GET " + path +
      " HTTP/1.0\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n";
  if (::send(fd, req.data(), req.size(), 0) < 0) {
    ::close(fd);
    return "";
  }
  std::string out;
  char buf[4096];
  for (ssize_t n; (n = ::recv(fd, buf, sizeof(buf), 0)) > 0;)
    out.append(buf, static_cast<size_t>(n));
  ::close(fd);
  return out;
}

} // namespace chimera::monitoring::testing
