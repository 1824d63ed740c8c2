#include "common/resource_path.h"

#include <cstdlib>
#include <system_error>

namespace chimera::common {

std::filesystem::path resource_path(const std::string& relative) {
  namespace fs = std::filesystem;
  if (const char* dir = std::getenv("CHIMERA_DATA_DIR"); dir && *dir) return fs::path(dir) / relative;
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    const fs::path installed = exe.parent_path().parent_path() / "share" / "chimera" / relative;
    if (fs::exists(installed, ec)) return installed;
  }
  return fs::path(CHIMERA_SOURCE_DIR) / relative;
}

}  // namespace chimera::common
