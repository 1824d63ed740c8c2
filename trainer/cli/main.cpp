// The `chimera` executable: parses the subcommand, runs it, and turns every
// error into one clear line on stderr and an exit code (DESIGN.md §8):
//   2  usage / config / refused input (std::invalid_argument and CLI11 errors)
//   1  runtime failure (any other exception)
// Under several ranks an error ends the whole job (MPI_Abort with that code, the rank named): a
// rank that just returned would leave the others waiting in their next collective until
// distributed.timeout_s, and itself in MPI_Finalize, which waits for them.
#include <c10/util/Exception.h>

#include <cstdio>
#include <cstdlib>
#include <iostream>

#include "launch/world.h"
#include "trainer/cli/command.h"

namespace {

// c10::Error carries a C++ backtrace in what(); keep the first line only.
std::string first_line(const std::string& text) { return text.substr(0, text.find('\n')); }

// After the error line the process ends at once: the stack has unwound (writers removed their
// temporary files), but static destructors are skipped. HDF5's at-exit close would otherwise
// meet the objects a failed write could not close (a full disk) and crash with SIGSEGV.
[[noreturn]] void fail(int code, const std::string& what) {
  const std::string line = "error: " + first_line(what);
  auto* world = chimera::launch::World::current();
  if (world && world->size() > 1) world->abort(code, line);
  std::cerr << "chimera: " << line << std::endl;
  if (world) world->finalize();
  std::cout.flush();
  std::fflush(nullptr);
  std::_Exit(code);
}

}  // namespace

int main(int argc, char** argv) {
  using namespace chimera::cli;
  CLI::App app{"Chimera: distil a full-history transformer teacher into a recurrent transformer memory"};
  app.set_version_flag("--version", std::string("chimera ") + CHIMERA_VERSION);
  app.require_subcommand(1);
  app.fallthrough(false);

  CommandSet commands(app);
  add_simulate_command(commands);
  add_pretrain_encoder_command(commands);
  add_train_teacher_command(commands);
  add_build_cache_command(commands);
  add_distill_command(commands);
  add_eval_command(commands);
  add_quickstart_command(commands);
  add_bench_command(commands);
  add_info_command(commands);
  add_checkpoint_command(commands);
  add_cache_command(commands);
  add_config_command(commands);

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::cerr << "chimera: " << e.what() << " (see chimera --help)\n";
    return 2;
  }

  try {
    const auto* run = commands.selected();
    return run ? (*run)() : 2;
  } catch (const std::invalid_argument& e) {
    fail(2, e.what());
  } catch (const c10::Error& e) {
    fail(1, e.what_without_backtrace());
  } catch (const std::exception& e) {
    fail(1, e.what());
  }
}
