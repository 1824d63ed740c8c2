#include "monitoring/file_sd.h"

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include <unistd.h>

namespace chimera::monitoring {
namespace {

std::string json_string(const std::string &s) {
  std::ostringstream os;
  os << '"';
  for (unsigned char c : s) {
    if (c == '"' || c == '\\') {
      os << '\\' << c;
    } else if (c < 0x20) {
      char buf[8];
      std::snprintf(buf, sizeof(buf), "\\u%04x", c);
      os << buf;
    } else {
      os << c;
    }
  }
  os << '"';
  return os.str();
}

} // namespace

std::string file_sd_json(const std::vector<std::string> &endpoints,
                         const std::string &job, const std::string &stage) {
  std::ostringstream os;
  os << "[";
  bool first = true;
  for (size_t rank = 0; rank < endpoints.size(); ++rank) {
    if (endpoints[rank].empty())
      continue;
    os << (first ? "\n" : ",\n") << "  {\"targets\": ["
       << json_string(endpoints[rank])
       << "], \"labels\": {\"job\": " << json_string(job)
       << ", \"stage\": " << json_string(stage) << ", \"rank\": \"" << rank
       << "\"}}";
    first = false;
  }
  os << "\n]\n";
  return os.str();
}

void write_file_sd(const std::string &path,
                   const std::vector<std::string> &endpoints,
                   const std::string &job, const std::string &stage) {
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  {
    std::ofstream out(tmp, std::ios::trunc);
    out << file_sd_json(endpoints, job, stage);
    out.flush();
    if (!out)
      throw std::runtime_error("monitoring.sd_file: cannot write " + tmp +
                               ": " + std::strerror(errno));
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const std::string err = std::strerror(errno);
    std::remove(tmp.c_str());
    throw std::runtime_error("monitoring.sd_file: cannot replace " + path +
                             ": " + err);
  }
}

void remove_file_sd(const std::string &path) {
  if (std::remove(path.c_str()) != 0 && errno != ENOENT)
    throw std::runtime_error("monitoring.sd_file: cannot remove " + path +
                             ": " + std::strerror(errno));
}

} // namespace chimera::monitoring
