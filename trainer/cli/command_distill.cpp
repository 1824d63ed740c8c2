// `chimera distill`: Train the Kinaema student by segment-wise distillation (weight=0: Kinaema baseline).
#include "trainer/cli/command.h"

namespace chimera::cli {

void add_distill_command(CommandSet& commands) {
  static CommonArgs args;
  commands.add("distill", "Train the Kinaema student by segment-wise distillation (weight=0: Kinaema baseline)", args, [] {
    args.load();  // validate the config even before the stage exists
    return not_implemented("distill");
  });
}

}  // namespace chimera::cli
