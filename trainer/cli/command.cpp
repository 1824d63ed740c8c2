#include "trainer/cli/command.h"

#include <iostream>

namespace chimera::cli {

CLI::App* CommandSet::add(const std::string& name, const std::string& description, CommonArgs& args,
                          std::function<int()> run, const std::function<void(CLI::App*)>& leading) {
  CLI::App* sub = root_.add_subcommand(name, description);
  sub->add_option("-c,--config", args.config_path, "YAML config file (defaults: the paper's values)");
  if (leading) leading(sub);
  sub->add_option("overrides", args.overrides, "dotted.key=value overrides, applied in order")
      ->type_name("KEY=VALUE");
  commands_.emplace_back(sub, std::move(run));
  return sub;
}

const std::function<int()>* CommandSet::selected() const {
  for (const auto& [app, run] : commands_) {
    if (app->parsed()) return &run;
  }
  return nullptr;
}

int not_implemented(const std::string& name) {
  std::cerr << "chimera " << name << ": not implemented yet\n";
  return 1;
}

}  // namespace chimera::cli
