// `chimera config print|keys`: the resolved config as YAML, or every key.
#include <iostream>

#include "trainer/cli/command.h"

namespace chimera::cli {

void add_config_command(CommandSet& commands) {
  static CommonArgs args;
  static std::string action;
  commands.add("config", "Print the resolved config (print) or list every key (keys)", args, [] {
    if (action == "keys") {
      for (const auto& key : config::list_keys()) {
        std::cout << key.key << " (" << key.type << "): " << key.help << "\n";
      }
      return 0;
    }
    std::cout << config::to_yaml(args.load());
    return 0;
  }, [](CLI::App* sub) {
    sub->add_option("action", action, "print | keys")->required()->check(CLI::IsMember({"print", "keys"}));
  });
}

}  // namespace chimera::cli
