#pragma once
// Checkpoint settings (`checkpoint.*`).
// Each struct lists its fields once in `visit` (YAML read/write, overrides and
// key listing all reuse it) and checks itself in `validate`; cross-area checks
// live in Config::validate (config.cpp).
#include <cstdint>
#include <string>
#include <vector>

#include "trainer/config/validator.h"

namespace chimera::config {

struct CheckpointConfig {
  int64_t every_steps = 1000;
  int64_t keep = 3;
  bool async = false;
  std::string resume = "";  // "" | auto | path

  template <class V>
  void visit(V& v) {
    v.field("every_steps", every_steps, "save every k optimizer steps");
    v.field("keep", keep, "complete checkpoints kept");
    v.field("async", async, "write in a background thread");
    v.field("resume", resume, "'' (fresh), auto (latest valid) or a checkpoint path");
  }
  void validate(const Validator& c) const {
    c.positive("every_steps", every_steps);
    c.positive("keep", keep);
  }
};

}  // namespace chimera::config
