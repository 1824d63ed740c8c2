#pragma once
// Evaluation settings (`eval.*`).
// Each struct lists its fields once in `visit` (YAML read/write, overrides and
// key listing all reuse it) and checks itself in `validate`; cross-area checks
// live in Config::validate (config.cpp).
#include <cstdint>
#include <string>
#include <vector>

#include "trainer/config/validator.h"

namespace chimera::config {

struct EvalConfig {
  std::vector<std::string> checkpoints;
  std::string split = "test";
  std::vector<int64_t> seq_lens = {200, 800};
  std::string queries = "alt";  // alt | observed
  int64_t episodes = 0;  // 0 = all
  bool save_predictions = false;
  std::string out = "runs/eval";
  // The student rollout's weights: auto = a bf16 copy on GPU when train.bf16 (the default),
  // fp32 elsewhere; fp32 = full precision on GPU too (e.g. to check a bf16 result).
  std::string precision = "auto";  // auto | fp32 | bf16

  template <class V>
  void visit(V& v) {
    v.field("checkpoints", checkpoints, "checkpoints to evaluate");
    v.field("split", split, "val|test");
    v.field("seq_lens", seq_lens, "sequence lengths to evaluate at");
    v.field("queries", queries, "alt|observed query views");
    v.field("episodes", episodes, "episodes to evaluate (0 = all)");
    v.field("save_predictions", save_predictions, "write predictions.h5");
    v.field("out", out, "output directory");
    v.field("precision", precision, "auto|fp32|bf16: the student rollout's weights on GPU");
  }
  void validate(const Validator& c) const {
    c.one_of("split", split, {"train", "val", "test"});
    c.require(!seq_lens.empty(), "seq_lens", "must not be empty");
    for (int64_t t : seq_lens) c.require(t > 0, "seq_lens", "entries must be > 0", t);
    c.one_of("queries", queries, {"alt", "observed"});
    c.non_negative("episodes", episodes);
    c.one_of("precision", precision, {"auto", "fp32", "bf16"});
  }
};

}  // namespace chimera::config
