#pragma once
// Which settings differ between two configs (defined in config.cpp, beside the YAML writer
// whose text it compares).
#include <string>
#include <vector>

#include "trainer/config/config.h"

namespace chimera::config {

// A leaf whose value differs, each value as its YAML text (e.g. {"train.batch_size", "16", "8"}).
struct ConfigChange {
  std::string key, before, after;
};

// The changed leaves in declaration order: what a resume reports as changed.
std::vector<ConfigChange> changed_keys(const Config& before, const Config& after);

}  // namespace chimera::config
