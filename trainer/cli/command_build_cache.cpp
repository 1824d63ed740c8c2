// `chimera build-cache`: run the frozen teacher (distill.teacher_checkpoint) once over
// data.train and store the bottleneck targets for every segment end of the plan
// (distill.* + cache.stride) in cache.out (trainer/cache/FORMAT.md). Under mpirun /
// srun each rank writes its own shard. Rerunning a killed build resumes it.
#include "trainer/cache/cache_builder.h"
#include "trainer/cli/command.h"

namespace chimera::cli {

void add_build_cache_command(CommandSet& commands) {
  static CommonArgs args;
  commands.add("build-cache", "Run the frozen teacher once and store the bottleneck targets for every segment end",
               args, [] { return trainer::cache::run_build_cache(args.load()); });
}

}  // namespace chimera::cli
