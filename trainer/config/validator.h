#pragma once
// Collects the checks of a config section; the first failure throws a
// ConfigError naming the dotted key, e.g. "model.student.heads: must be > 0 (got 0)".
#include <sstream>
#include <string>
#include <vector>

#include "trainer/config/config_error.h"

namespace chimera::config {

class Validator {
 public:
  explicit Validator(std::string prefix = "") : prefix_(std::move(prefix)) {}

  // A validator for a nested section: keys are reported as "<prefix>.<name>.<key>".
  Validator section(const std::string& name) const { return Validator(path(name)); }

  // Fails with "<key>: <message> (got <value>)" unless `ok`.
  template <class T>
  void require(bool ok, const std::string& key, const std::string& message, const T& value) const {
    if (ok) return;
    std::ostringstream os;
    os << path(key) << ": " << message << " (got " << value << ")";
    throw ConfigError(os.str());
  }
  void require(bool ok, const std::string& key, const std::string& message) const {
    if (!ok) throw ConfigError(path(key) + ": " + message);
  }

  template <class T>
  void positive(const std::string& key, const T& value) const {
    require(value > T(0), key, "must be > 0", value);
  }
  template <class T>
  void non_negative(const std::string& key, const T& value) const {
    require(value >= T(0), key, "must be >= 0", value);
  }
  template <class T>
  void in_range(const std::string& key, const T& value, const T& lo, const T& hi) const {
    std::ostringstream os;
    os << "must be in [" << lo << ", " << hi << "]";
    require(value >= lo && value <= hi, key, os.str(), value);
  }
  void one_of(const std::string& key, const std::string& value,
              std::initializer_list<const char*> allowed) const {
    one_of(key, value, std::vector<std::string>(allowed.begin(), allowed.end()));
  }

  void one_of(const std::string& key, const std::string& value, const std::vector<std::string>& allowed) const {
    std::string list;
    for (const auto& a : allowed) {
      if (value == a) return;
      list += (list.empty() ? "" : "|") + a;
    }
    require(false, key, "must be one of " + list, "'" + value + "'");
  }

  std::string path(const std::string& key) const { return prefix_.empty() ? key : prefix_ + "." + key; }

 private:
  std::string prefix_;
};

}  // namespace chimera::config
