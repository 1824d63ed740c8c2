// `chimera train-teacher`: Train the LBHT teacher (or History Transformer) with L_RPE + L_MIM.
#include "trainer/cli/command.h"

namespace chimera::cli {

void add_train_teacher_command(CommandSet& commands) {
  static CommonArgs args;
  commands.add("train-teacher", "Train the LBHT teacher (or History Transformer) with L_RPE + L_MIM", args, [] {
    args.load();  // validate the config even before the stage exists
    return not_implemented("train-teacher");
  });
}

}  // namespace chimera::cli
