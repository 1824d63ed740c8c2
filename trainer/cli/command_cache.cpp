// `chimera cache`: Inspect and verify teacher-target caches.
#include "trainer/cli/command.h"

namespace chimera::cli {

void add_cache_command(CommandSet& commands) {
  static CommonArgs args;
  commands.add("cache", "Inspect and verify teacher-target caches", args, [] {
    args.load();  // validate the config even before the stage exists
    return not_implemented("cache");
  });
}

}  // namespace chimera::cli
