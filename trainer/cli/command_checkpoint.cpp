// `chimera checkpoint`: Inspect, compare and export checkpoints.
#include "trainer/cli/command.h"

namespace chimera::cli {

void add_checkpoint_command(CommandSet& commands) {
  static CommonArgs args;
  commands.add("checkpoint", "Inspect, compare and export checkpoints", args, [] {
    args.load();  // validate the config even before the stage exists
    return not_implemented("checkpoint");
  });
}

}  // namespace chimera::cli
