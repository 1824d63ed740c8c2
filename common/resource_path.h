#pragma once
// Where the files that ship beside the binary are (configs/, the report's plot script, the bench
// references), named by their path in the source tree, e.g. "configs/quickstart.yaml":
//   1. $CHIMERA_DATA_DIR/<relative>, when that variable is set;
//   2. <prefix>/share/chimera/<relative>, for a binary installed as <prefix>/bin/chimera
//      (`cmake --install`), when that file exists;
//   3. <source tree>/<relative> (a binary run from its build tree).
// The first that applies is returned whether or not the file exists (callers name it in their error).
#include <filesystem>
#include <string>

namespace chimera::common {

std::filesystem::path resource_path(const std::string& relative);

}  // namespace chimera::common
