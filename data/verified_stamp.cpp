#include "data/verified_stamp.h"

#include <sys/stat.h>

#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "common/sha256.h"
#include "data/hdf5_util.h"

namespace chimera::data {
namespace {

// {"name": [size, mtime_ns]} of the files as they are now; empty when one is missing.
nlohmann::json file_states(const std::vector<std::filesystem::path>& files) {
  nlohmann::json states = nlohmann::json::object();
  for (const auto& file : files) {
    struct stat st {};
    if (::stat(file.c_str(), &st) != 0) return nlohmann::json::object();
    const long long mtime_ns = static_cast<long long>(st.st_mtim.tv_sec) * 1000000000LL + st.st_mtim.tv_nsec;
    states[file.filename().string()] = {static_cast<long long>(st.st_size), mtime_ns};
  }
  return states;
}

}  // namespace

bool stamp_matches(const std::filesystem::path& stamp, const std::vector<std::filesystem::path>& files) {
  std::ifstream in(stamp);
  if (!in) return false;
  try {
    const nlohmann::json recorded = nlohmann::json::parse(in);
    const nlohmann::json now = file_states(files);
    return !now.empty() && recorded == now;
  } catch (const nlohmann::json::exception&) {
    return false;  // an unreadable stamp: check again
  }
}

void write_stamp(const std::filesystem::path& stamp, const std::vector<std::filesystem::path>& files) {
  const nlohmann::json states = file_states(files);
  if (states.empty()) return;
  const std::string tmp = stamp.string() + ".tmp";
  {
    std::ofstream out(tmp);
    out << states.dump() << "\n";
    if (!out) {
      std::error_code ec;
      std::filesystem::remove(tmp, ec);
      return;
    }
  }
  std::error_code ec;
  std::filesystem::rename(tmp, stamp, ec);
  if (ec) std::filesystem::remove(tmp, ec);
}

void verify_against_manifest(const std::filesystem::path& file, bool force) {
  const std::filesystem::path sidecar = file.string() + ".manifest.json";
  std::ifstream in(sidecar);
  if (!in) return;
  std::string recorded;
  try {
    recorded = nlohmann::json::parse(in).value("file_sha256", "");
  } catch (const nlohmann::json::exception& e) {
    throw DataError(sidecar.string() + ": not a JSON manifest (" + e.what() + ")");
  }
  if (recorded.empty()) return;
  const std::filesystem::path stamp = file.string() + ".verified";
  if (!force && stamp_matches(stamp, {file})) return;
  const std::string actual = common::Sha256::of_file(file.string());
  if (actual != recorded) {
    throw DataError(file.string() + ": sha256 " + actual.substr(0, 12) + "... differs from the " +
                    recorded.substr(0, 12) + "... its manifest records (" + sidecar.filename().string() +
                    "): the file changed since it was written; simulate it again");
  }
  write_stamp(stamp, {file});
}

}  // namespace chimera::data
