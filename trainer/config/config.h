#pragma once
// The whole resolved configuration of a Chimera run, and how it is read:
//   Config c = load_config("configs/tiny.yaml", {"optim.lr=3e-4"});
// Unknown keys, wrong types, malformed overrides and out-of-range values throw
// ConfigError naming the dotted key (and file:line where there is one).
#include <string>
#include <vector>

#include "trainer/config/sections.h"

namespace chimera::config {

struct Config {
  DataConfig data;
  ModelConfig model;
  TrainConfig train;
  DistillConfig distill;
  PretrainConfig pretrain;
  CacheConfig cache;
  OptimConfig optim;
  CheckpointConfig checkpoint;
  DistributedConfig distributed;
  MonitoringConfig monitoring;
  EvalConfig eval;
  ValidationConfig validation;

  template <class V>
  void visit(V& v) {
    v.section("data", data);
    v.section("model", model);
    v.section("train", train);
    v.section("distill", distill);
    v.section("pretrain", pretrain);
    v.section("cache", cache);
    v.section("optim", optim);
    v.section("checkpoint", checkpoint);
    v.section("distributed", distributed);
    v.section("monitoring", monitoring);
    v.section("eval", eval);
    v.section("validation", validation);
  }
  // Per-section checks plus the cross-field ones; throws ConfigError.
  void validate() const;
};

// Reads `path` (empty = defaults only), applies `overrides` ("a.b.c=value",
// value parsed as YAML) in order, validates.
Config load_config(const std::string& path, const std::vector<std::string>& overrides = {});

// Parses a config from YAML text (e.g. the one stored in a checkpoint); `source`
// names it in errors. Validates.
Config parse_config(const std::string& yaml_text, const std::string& source);

// Applies one "a.b.c=value" override to `config` (no validation).
void apply_override(Config& config, const std::string& override_text);

// The config as YAML, every field in declaration order (round-trips through load_config).
std::string to_yaml(const Config& config);

// Every dotted leaf key ("model.student.heads") with its help text.
struct KeyInfo {
  std::string key;
  std::string type;
  std::string help;
};
std::vector<KeyInfo> list_keys();

}  // namespace chimera::config
