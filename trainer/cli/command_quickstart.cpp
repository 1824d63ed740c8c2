// `chimera quickstart`: The whole pipeline on a tiny CPU-sized config, end to end.
#include "trainer/cli/command.h"

namespace chimera::cli {

void add_quickstart_command(CommandSet& commands) {
  static CommonArgs args;
  commands.add("quickstart", "The whole pipeline on a tiny CPU-sized config, end to end", args, [] {
    args.load();  // validate the config even before the stage exists
    return not_implemented("quickstart");
  });
}

}  // namespace chimera::cli
