// `chimera bench CASE [--json] [key=value...]`: the benchmarks. They print numbers (medians
// after warm-up, with the device they ran on) and never assert timings.
#include <functional>
#include <iostream>
#include <map>

#include "trainer/bench/bench_report.h"
#include "trainer/cli/command.h"

namespace chimera::cli {
namespace {

using CaseFn = std::function<void(const bench::BenchArgs&, bench::Report&)>;

const std::map<std::string, CaseFn>& cases() {
  static const std::map<std::string, CaseFn> table = {
      {"simulate", bench::bench_simulate},
  };
  return table;
}

}  // namespace

void add_bench_command(CommandSet& commands) {
  static CommonArgs args;
  static std::string name;
  static bool json = false;
  static int repeats = 5;
  CLI::App* sub = commands.add(
      "bench", "Benchmarks (throughput, latency, scaling), machine-readable with --json", args,
      [] {
        bench::BenchArgs bench_args;
        bench_args.config = args.load();
        bench_args.repeats = repeats;
        bench::Report report;
        cases().at(name)(bench_args, report);
        if (json) {
          report.print_json(std::cout);
        } else {
          report.print_table(std::cout);
        }
        return 0;
      },
      [](CLI::App* sub) {
        std::vector<std::string> known;
        for (const auto& entry : cases()) known.push_back(entry.first);
        sub->add_option("case", name, "benchmark case")->required()->check(CLI::IsMember(known));
      });
  sub->add_flag("--json", json, "print the records as JSON");
  sub->add_option("--repeats", repeats, "timed repetitions after warm-up")->check(CLI::PositiveNumber);
}

}  // namespace chimera::cli
