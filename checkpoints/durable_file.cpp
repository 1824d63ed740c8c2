#include "checkpoints/durable_file.h"

#include <fcntl.h>
#include <ftw.h>
#include <stdio.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace chimera::checkpoints::durable {
namespace fs = std::filesystem;

namespace {

[[noreturn]] void fail(const std::string& what, const fs::path& path) {
  throw std::runtime_error(what + " " + path.string() + ": " + std::strerror(errno));
}

}  // namespace

void write_file(const fs::path& path, const std::string& bytes) {
  int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) fail("cannot create", path);
  size_t done = 0;
  while (done < bytes.size()) {
    ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      int saved = errno;
      ::close(fd);
      errno = saved;
      fail("cannot write", path);
    }
    done += static_cast<size_t>(n);
  }
  if (::fsync(fd) != 0) {
    int saved = errno;
    ::close(fd);
    errno = saved;
    fail("cannot fsync", path);
  }
  if (::close(fd) != 0) fail("cannot close", path);
}

void sync_dir(const fs::path& dir) {
  int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) fail("cannot open directory", dir);
  // Some file systems (e.g. certain network mounts) refuse fsync on directories: not fatal.
  if (::fsync(fd) != 0 && errno != EINVAL && errno != ENOTSUP) {
    int saved = errno;
    ::close(fd);
    errno = saved;
    fail("cannot fsync directory", dir);
  }
  ::close(fd);
}

void replace_file(const fs::path& path, const std::string& bytes) {
  fs::path tmp = path;
  tmp += ".tmp";
  try {
    write_file(tmp, bytes);
  } catch (...) {
    ::unlink(tmp.c_str());  // a full disk leaves no partial temp file behind
    throw;
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const int saved = errno;
    ::unlink(tmp.c_str());
    errno = saved;
    fail("cannot rename onto", path);
  }
  sync_dir(path.parent_path().empty() ? fs::path(".") : path.parent_path());
}

void rename_dir(const fs::path& from, const fs::path& to) {
  std::error_code ec;
  if (!fs::exists(to, ec)) {
    if (::rename(from.c_str(), to.c_str()) != 0) fail("cannot rename " + from.string() + " to", to);
    return;
  }
  // Swap the two directories in one step, then remove the old one (now at `from`).
  if (::renameat2(AT_FDCWD, from.c_str(), AT_FDCWD, to.c_str(), RENAME_EXCHANGE) != 0) {
    // No RENAME_EXCHANGE (old kernel / file system): move the old one aside first.
    fs::path aside = to;
    aside += ".replaced";
    remove_tree(aside, ec);
    if (::rename(to.c_str(), aside.c_str()) != 0) fail("cannot move aside", to);
    if (::rename(from.c_str(), to.c_str()) != 0) fail("cannot rename " + from.string() + " to", to);
    remove_tree(aside, ec);
    return;
  }
  remove_tree(from, ec);
}

bool remove_tree(const fs::path& path, std::error_code& ec) {
  ec.clear();
  struct stat st;
  if (::lstat(path.c_str(), &st) != 0) {
    if (errno == ENOENT) return true;
    ec.assign(errno, std::generic_category());
    return false;
  }
  // Depth first, no symlink following: children before their folder.
  auto remove_one = [](const char* p, const struct stat*, int, struct FTW*) -> int { return ::remove(p); };
  if (::nftw(path.c_str(), remove_one, 16, FTW_DEPTH | FTW_PHYS) != 0) {
    ec.assign(errno ? errno : EIO, std::generic_category());
    return false;
  }
  return true;
}

void remove_tree(const fs::path& path) {
  std::error_code ec;
  if (!remove_tree(path, ec)) throw std::runtime_error("cannot remove " + path.string() + ": " + ec.message());
}

std::string read_file(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot open " + path.string());
  std::ostringstream os;
  os << in.rdbuf();
  if (in.bad()) throw std::runtime_error("read error in " + path.string());
  return os.str();
}

}  // namespace chimera::checkpoints::durable
