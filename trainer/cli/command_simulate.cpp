// `chimera simulate`: Generate Mem-RPE episodes with the built-in simulator into HDF5.
#include "trainer/cli/command.h"

namespace chimera::cli {

void add_simulate_command(CommandSet& commands) {
  static CommonArgs args;
  commands.add("simulate", "Generate Mem-RPE episodes with the built-in simulator into HDF5", args, [] {
    args.load();  // validate the config even before the stage exists
    return not_implemented("simulate");
  });
}

}  // namespace chimera::cli
