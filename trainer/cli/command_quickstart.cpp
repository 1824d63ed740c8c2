// `chimera quickstart [--out DIR]`: the whole pipeline on a CPU-sized config.
#include <ctime>

#include "common/resource_path.h"
#include "trainer/cli/command.h"
#include "trainer/quickstart.h"

namespace chimera::cli {

void add_quickstart_command(CommandSet& commands) {
  static CommonArgs args;
  static std::string out;
  CLI::App* sub = commands.add("quickstart", "The whole pipeline on a tiny CPU-sized config, end to end", args, [] {
    if (args.config_path.empty()) args.config_path = common::resource_path("configs/quickstart.yaml").string();
    if (out.empty()) {
      char stamp[32];
      const std::time_t now = std::time(nullptr);
      std::strftime(stamp, sizeof(stamp), "%Y%m%d-%H%M%S", std::localtime(&now));
      out = std::string("runs/quickstart-") + stamp;
    }
    return trainer::run_quickstart(args.load(), out);
  });
  sub->add_option("--out", out, "run directory (default runs/quickstart-<time>)");
}

}  // namespace chimera::cli
