// `chimera distill`: segment-wise distillation of the student; --baseline (or
// distill.weight=0) trains the plain Kinaema baseline on L_RPE alone.
#include "trainer/cli/command.h"
#include "trainer/distill_stage.h"

namespace chimera::cli {

void add_distill_command(CommandSet& commands) {
  static CommonArgs args;
  static bool baseline = false;
  CLI::App* sub = commands.add(
      "distill", "Train the Kinaema student by segment-wise distillation (weight=0: Kinaema baseline)", args, [] {
        auto overrides = args.overrides;
        if (baseline) overrides.push_back("distill.weight=0");
        return trainer::run_distillation(config::load_config(args.config_path, overrides));
      });
  sub->add_flag("--baseline", baseline, "train the Kinaema baseline (same as distill.weight=0)");
}

}  // namespace chimera::cli
