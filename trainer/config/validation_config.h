#pragma once
// Validation during training (`validation.*`): the held-out curve a run is trained along and,
// with `patience`, stopped at its plateau (trainer/eval/validation_curve.h).
// Each struct lists its fields once in `visit` (YAML read/write, overrides and
// key listing all reuse it) and checks itself in `validate`; cross-area checks
// live in Config::validate (config.cpp).
#include <cstdint>
#include <string>

#include "trainer/config/validator.h"

namespace chimera::config {

struct ValidationConfig {
  int64_t every_steps = 0;  // 0 = off
  std::string data;         // the episode file validated on; "" = data.val (held-out scenes)
  int64_t episodes = 32;    // the first this many of the split (0 = all)
  int64_t seq_len = 0;      // 0 = the stage's longest training T (train.max_len, distill.max_len)
  // rpe_loss: L_RPE, the L1 distance of the 12 pose outputs, mean over the queries (lower is better); accuracy:
  // the 2m/90° accuracy in % (higher is better). Both are recorded; this one decides the plateau.
  std::string metric = "rpe_loss";
  int64_t patience = 0;    // > 0: stop after this many validations in a row without improvement
  double min_delta = 0.0;  // an improvement smaller than this (in the metric's units) does not count

  template <class V>
  void visit(V& v) {
    v.field("every_steps", every_steps, "validate every k optimizer steps and at the end (0 = off)");
    v.field("data", data, "episode file validated on (empty = data.val)");
    v.field("episodes", episodes, "episodes validated on, the split's first (0 = all)");
    v.field("seq_len", seq_len, "sequence length T validated at (0 = the stage's longest training T)");
    v.field("metric", metric, "rpe_loss|accuracy: the metric the plateau is judged on (accuracy: 2m/90 deg, in %)");
    v.field("patience", patience, "stop after this many validations without improvement (0 = never stop early)");
    v.field("min_delta", min_delta, "smallest change of the metric that counts as an improvement");
  }
  void validate(const Validator& c) const {
    c.non_negative("every_steps", every_steps);
    c.non_negative("episodes", episodes);
    c.non_negative("seq_len", seq_len);
    c.one_of("metric", metric, {"rpe_loss", "accuracy"});
    c.non_negative("patience", patience);
    c.non_negative("min_delta", min_delta);
    c.require(patience == 0 || every_steps > 0, "patience", "needs validation.every_steps > 0", patience);
  }
};

}  // namespace chimera::config
