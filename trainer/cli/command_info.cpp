// `chimera info`: Parameter counts, memory size and FLOPs of the configured models.
#include "trainer/cli/command.h"

namespace chimera::cli {

void add_info_command(CommandSet& commands) {
  static CommonArgs args;
  commands.add("info", "Parameter counts, memory size and FLOPs of the configured models", args, [] {
    args.load();  // validate the config even before the stage exists
    return not_implemented("info");
  });
}

}  // namespace chimera::cli
