// `chimera build-cache`: Run the frozen teacher once and store the bottleneck targets for every segment end.
#include "trainer/cli/command.h"

namespace chimera::cli {

void add_build_cache_command(CommandSet& commands) {
  static CommonArgs args;
  commands.add("build-cache", "Run the frozen teacher once and store the bottleneck targets for every segment end", args, [] {
    args.load();  // validate the config even before the stage exists
    return not_implemented("build-cache");
  });
}

}  // namespace chimera::cli
