#include "trainer/eval/model_names.h"

#include <algorithm>
#include <filesystem>
#include <stdexcept>

namespace chimera::trainer {
namespace {

// The last component of a path as written ("runs/chimera/" -> "chimera").
std::string folder_name(const std::string& path) {
  std::filesystem::path p(path);
  if (!p.has_filename()) p = p.parent_path();  // a trailing '/'
  return p.filename().string();
}

}  // namespace

std::vector<std::string> unique_display_names(const std::vector<std::string>& names,
                                              const std::vector<std::string>& given_paths) {
  if (names.size() != given_paths.size()) {
    throw std::invalid_argument("unique_display_names: " + std::to_string(names.size()) + " names for " +
                                std::to_string(given_paths.size()) + " paths");
  }
  std::vector<std::string> folders;
  for (const auto& path : given_paths) folders.push_back(folder_name(path));
  std::vector<std::string> out = names;
  for (size_t i = 0; i < names.size(); ++i) {
    if (std::count(names.begin(), names.end(), names[i]) == 1) continue;
    // Folder names of the models that share this display name: the short tag is enough
    // unless two of them are equal.
    bool folders_apart = true;
    for (size_t j = 0; j < names.size(); ++j) {
      if (j != i && names[j] == names[i] && folders[j] == folders[i]) folders_apart = false;
    }
    out[i] = names[i] + " [" + (folders_apart ? folders[i] : given_paths[i]) + "]";
  }
  return out;
}

}  // namespace chimera::trainer
