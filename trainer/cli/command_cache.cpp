// `chimera cache verify PATH`: checks every shard of a teacher-target cache against
// its manifest (presence, size, sha256, structure, counts, index vs plan) and names
// each problem. Exit codes: 0 valid, 2 invalid or not a cache.
#include <iostream>

#include "trainer/cache/cache_verify.h"
#include "trainer/cli/command.h"

namespace chimera::cli {

void add_cache_command(CommandSet& commands) {
  static CommonArgs args;
  static CLI::App* verify = nullptr;
  static std::string path;
  commands.add("cache", "Inspect and verify teacher-target caches (verify)", args, [] {
    const auto report = trainer::cache::verify_cache(path);
    for (const auto& note : report.notes) std::cout << "note: " << note << "\n";
    if (!report.ok()) {
      for (const auto& problem : report.problems) std::cerr << "chimera: error: " << problem << "\n";
      std::cerr << "chimera: error: " << path << ": invalid teacher-target cache (" << report.problems.size()
                << " problem" << (report.problems.size() == 1 ? "" : "s") << ")\n";
      return 2;
    }
    std::cout << "ok: " << path << ": " << report.shards << " shard(s), " << report.episodes << " episodes, "
              << report.targets << " targets, " << report.bytes << " bytes verified\n";
    return 0;
  }, [](CLI::App* sub) {
    sub->require_subcommand(1);
    verify = sub->add_subcommand("verify", "Check every shard against the manifest (counts, sizes, sha256)");
    verify->add_option("path", path, "cache folder (cache.out)")->required();
  });
}

}  // namespace chimera::cli
