#pragma once
// How subcommands plug into the `chimera` CLI. Each subcommand lives in its own
// command_<name>.cpp and defines `void add_<name>_command(CommandSet&)`; it adds
// its CLI11 subcommand and the function to run. Every subcommand takes
// `--config FILE` and any number of `dotted.key=value` overrides.
#include <CLI/CLI.hpp>

#include <functional>
#include <string>
#include <vector>

#include "trainer/config/config.h"

namespace chimera::cli {

// The options every subcommand shares.
struct CommonArgs {
  std::string config_path;
  std::vector<std::string> overrides;

  // Loads and validates the config (throws ConfigError -> exit 2).
  config::Config load() const { return config::load_config(config_path, overrides); }
};

class CommandSet {
 public:
  explicit CommandSet(CLI::App& root) : root_(root) {}

  // Adds a subcommand with --config and positional overrides; `run` returns the
  // exit code. `leading` adds positionals that come before the overrides
  // (e.g. `chimera checkpoint diff A B`).
  CLI::App* add(const std::string& name, const std::string& description, CommonArgs& args,
                std::function<int()> run, const std::function<void(CLI::App*)>& leading = {});

  // The function of the subcommand that was parsed, if any.
  const std::function<int()>* selected() const;

 private:
  CLI::App& root_;
  std::vector<std::pair<CLI::App*, std::function<int()>>> commands_;
};

// A subcommand whose capability lands in a later issue: says so, exits 1.
int not_implemented(const std::string& name);

void add_config_command(CommandSet& commands);
void add_simulate_command(CommandSet& commands);
void add_train_teacher_command(CommandSet& commands);
void add_pretrain_encoder_command(CommandSet& commands);
void add_build_cache_command(CommandSet& commands);
void add_distill_command(CommandSet& commands);
void add_eval_command(CommandSet& commands);
void add_quickstart_command(CommandSet& commands);
void add_bench_command(CommandSet& commands);
void add_info_command(CommandSet& commands);
void add_checkpoint_command(CommandSet& commands);
void add_cache_command(CommandSet& commands);

}  // namespace chimera::cli
