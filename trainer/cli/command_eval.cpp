// `chimera eval`: Mem-RPE accuracies, the paper's curves and a report.
#include "trainer/cli/command.h"

namespace chimera::cli {

void add_eval_command(CommandSet& commands) {
  static CommonArgs args;
  commands.add("eval", "Mem-RPE accuracies, the paper's curves and a report", args, [] {
    args.load();  // validate the config even before the stage exists
    return not_implemented("eval");
  });
}

}  // namespace chimera::cli
