// `chimera train-teacher`: train the LBHT teacher (or the History Transformer).
#include "trainer/cli/command.h"
#include "trainer/teacher_stage.h"

namespace chimera::cli {

void add_train_teacher_command(CommandSet& commands) {
  static CommonArgs args;
  commands.add("train-teacher", "Train the LBHT teacher (or History Transformer) with L_RPE + L_MIM", args,
               [] { return trainer::run_teacher_training(args.load()); });
}

}  // namespace chimera::cli
