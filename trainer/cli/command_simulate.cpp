// `chimera simulate --config F data.split=train data.episodes=N data.out=PATH`:
// generates Mem-RPE episodes with the built-in simulator into one HDF5 file
// (data/SCHEMA.md) plus "<PATH>.manifest.json".
#include <chrono>
#include <iostream>

#include "data/episode_file.h"
#include "data/verified_stamp.h"
#include "trainer/simulate_stage.h"
#include "trainer/cli/command.h"

namespace chimera::cli {
namespace {

// `--verify FILE`: validates an episode file completely (its sha256 against its manifest, schema,
// every episode's rows).
int verify(const std::string& path) {
  data::verify_against_manifest(path, /*force=*/true);
  data::EpisodeFile file(path);
  const auto& info = file.info();
  for (int64_t e = 0; e < info.episodes; ++e) {
    file.read_rgb(e, 0, info.lengths[e]);
    file.read_poses(e);
    file.read_odometry(e);
    file.read_alt_poses(e);
    file.read_alt_first_seen(e);
  }
  std::cout << path << ": ok (" << info.split << ", " << info.episodes << " episodes x " << info.length << " steps, "
            << info.alt_per_episode << " alternative views, " << info.image_size << "px, " << info.simulator << ")"
            << std::endl;
  return 0;
}

}  // namespace

void add_simulate_command(CommandSet& commands) {
  static CommonArgs args;
  static std::string verify_path;
  CLI::App* sub = commands.add("simulate", "Generate Mem-RPE episodes with the built-in simulator into HDF5", args, [] {
    if (!verify_path.empty()) return verify(verify_path);
    trainer::run_simulation(args.load());
    return 0;
  });
  sub->add_option("--verify", verify_path, "validate an existing episode file instead of simulating");
}

}  // namespace chimera::cli
