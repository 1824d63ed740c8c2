// `chimera eval`: Mem-RPE accuracies, the paper's curves and a report.
#include "trainer/cli/command.h"
#include "trainer/eval/eval_runner.h"

namespace chimera::cli {

void add_eval_command(CommandSet& commands) {
  static CommonArgs args;
  commands.add("eval", "Mem-RPE accuracies, the paper's curves and a report (eval.checkpoints=[a,b,...])", args,
               [] { return trainer::run_eval_command(args.load()); });
}

}  // namespace chimera::cli
