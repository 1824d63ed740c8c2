#pragma once
// Errors in the user's configuration (file, key, value). They derive from
// std::invalid_argument, which `main` maps to exit code 2 (usage error).
#include <stdexcept>
#include <string>

namespace chimera::config {

class ConfigError : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

}  // namespace chimera::config
