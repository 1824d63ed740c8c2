// `chimera bench CASE [--json] [key=value...]`: the benchmarks. They print numbers (medians
// after warm-up, with the device they ran on) and never assert timings.
// Model cases (sizes from the config, so `--config configs/tiny.yaml` runs them on a CPU):
//   student-step   inference step latency (update + decode) at batch 1 and 32, HBM limit beside
//   teacher-train  teacher forward+backward: seq/s, tokens/s, MFU at batch 32, T in {100,200,400}
//   student-train  one distillation step, T=200 per segment, N=distill.segments, 16 queries/segment
//   scaling        student per-step vs teacher forward, time and peak memory, T = 100..3200
//   scaling-dp     under mpirun (one rank per GPU): weak-scaling efficiency of a whole training
//                  step per stage, exposed all-reduce, reducer vs raw all-reduce bus bandwidth
// --activation-checkpointing none|encoder|full sets train.activation_checkpointing (teacher-train,
// student-train report it).
// --reference (student-step, teacher-train, student-train) also runs bench/reference (PyTorch
// eager) on the same sizes and adds our/their ratios; --compile-reference also its torch.compile twin.
#include <exception>
#include <functional>
#include <iostream>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include "launch/world.h"
#include "trainer/bench/bench_cache.h"
#include "trainer/bench/bench_report.h"
#include "trainer/cli/command.h"

namespace chimera::cli {
namespace {

using CaseFn = std::function<void(const bench::BenchArgs&, bench::Report&)>;

const std::map<std::string, CaseFn>& cases() {
  static const std::map<std::string, CaseFn> table = {
      {"simulate", bench::bench_simulate},
      {"loader", bench::bench_loader},
      {"cache", bench::bench_cache},
      {"student-step", bench::bench_student_step},
      {"teacher-train", bench::bench_teacher_train},
      {"student-train", bench::bench_student_train},
      {"scaling", bench::bench_scaling},
      {"scaling-dp", bench::bench_scaling_dp},
  };
  return table;
}

// "1,32" -> {1, 32}; every entry a positive integer.
std::vector<int64_t> parse_list(const std::string& flag, const std::string& text) {
  std::vector<int64_t> out;
  size_t pos = 0;
  while (pos < text.size()) {
    const size_t comma = std::min(text.find(',', pos), text.size());
    const std::string item = text.substr(pos, comma - pos);
    size_t used = 0;
    int64_t value = 0;
    try {
      value = std::stoll(item, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (item.empty() || used != item.size() || value <= 0) {
      throw std::invalid_argument("bench " + flag + ": expected positive integers separated by commas, got '" + text +
                                  "'");
    }
    out.push_back(value);
    pos = comma + 1;
  }
  return out;
}

}  // namespace

void add_bench_command(CommandSet& commands) {
  static CommonArgs args;
  static std::string name;
  static bool json = false;
  static int repeats = 5;
  static int warmup = 2;
  static bench::BenchArgs knobs;  // the model cases' flags (defaults in bench_report.h)
  static bool no_graph = false;
  static bool fp32_weights = false;
  static std::string batch_sizes, lengths;  // "1,32": parsed here, so overrides after them stay overrides
  static std::string checkpointing;         // "" = the config's train.activation_checkpointing
  CLI::App* sub = commands.add(
      "bench", "Benchmarks (throughput, latency, scaling), machine-readable with --json", args,
      [] {
        bench::BenchArgs bench_args;
        bench_args.config = args.load();
        bench_args.repeats = repeats;
        bench_args.warmup = warmup;
        bench_args.device = knobs.device;
        bench_args.batch_sizes = parse_list("--batch-sizes", batch_sizes);
        bench_args.lengths = parse_list("--lengths", lengths);
        bench_args.queries = knobs.queries;
        bench_args.bandwidth = knobs.bandwidth;
        bench_args.peak_flops = knobs.peak_flops;
        bench_args.graph = !no_graph;
        bench_args.bf16_weights = !fp32_weights;
        bench_args.reference = knobs.reference || knobs.compile_reference;
        bench_args.compile_reference = knobs.compile_reference;
        bench_args.profile = knobs.profile;
        if (!checkpointing.empty()) bench_args.config.train.activation_checkpointing = checkpointing;
        if (bench_args.reference && name != "student-step" && name != "teacher-train" && name != "student-train") {
          throw std::invalid_argument("bench --reference: only for student-step, teacher-train and student-train");
        }
        if (bench_args.queries == 0 && (name != "student-train" || bench_args.reference)) {
          throw std::invalid_argument(
              "bench --queries 0 (the paper's density): only for student-train, without --reference");
        }
        bench::Report report;
        // A case that fails part-way (out of memory at the largest size, say) still prints what
        // it measured before the error ends the command.
        std::exception_ptr failure;
        try {
          cases().at(name)(bench_args, report);
        } catch (...) {
          failure = std::current_exception();
        }
        // Under mpirun every rank measures (scaling-dp, cache); one report is printed.
        if (launch::World::get().is_rank0() && (!failure || !report.records().empty())) {
          if (json) {
            report.print_json(std::cout);
          } else {
            report.print_table(std::cout);
          }
          std::cout.flush();
        }
        if (failure) std::rethrow_exception(failure);
        return 0;
      },
      [](CLI::App* sub) {
        std::vector<std::string> known;
        for (const auto& entry : cases()) known.push_back(entry.first);
        sub->add_option("case", name, "benchmark case")->required()->check(CLI::IsMember(known));
      });
  sub->add_flag("--json", json, "print the records as JSON");
  sub->add_option("--repeats", repeats, "timed repetitions after warm-up")->check(CLI::PositiveNumber);
  sub->add_option("--warmup", warmup, "untimed repetitions first")->check(CLI::NonNegativeNumber);
  sub->add_option("--device", knobs.device, "cpu | cuda (default: train.device)")
      ->check(CLI::IsMember({"cpu", "cuda"}));
  sub->add_option("--batch-sizes", batch_sizes, "batch sizes to measure, e.g. 1,32 (default: per case)");
  sub->add_option("--lengths", lengths, "sequence lengths T, e.g. 100,200,400 (default: per case)");
  sub->add_option("--queries", knobs.queries,
                  "query images per sequence / per segment (student-train: 0 = the paper's density)")
      ->check(CLI::NonNegativeNumber);
  sub->add_option("--bandwidth", knobs.bandwidth, "memory bandwidth in bytes/s for the weight-bandwidth limit")
      ->check(CLI::PositiveNumber);
  sub->add_option("--peak-flops", knobs.peak_flops, "peak FLOP/s for MFU (bf16 dense)")->check(CLI::PositiveNumber);
  sub->add_option("--activation-checkpointing", checkpointing,
                  "none | encoder | full: recompute in backward (default: train.activation_checkpointing)")
      ->check(CLI::IsMember({"none", "encoder", "full"}));
  sub->add_flag("--no-graph", no_graph, "student-step / scaling: eager step only (no CUDA graph)");
  sub->add_flag("--fp32-weights", fp32_weights,
                "student-step / scaling: the graphed step on the fp32 master weights under autocast "
                "(default on CUDA: a bf16 copy of the weights)");
  sub->add_option(
      "--profile", knobs.profile,
      "student-step / teacher-train / student-train: one more step under the Kineto profiler; its Chrome trace goes "
      "to this folder and a summary (GPU busy fraction, top kernels) into the record");
  sub->add_flag("--reference", knobs.reference,
                "also time bench/reference (PyTorch eager, same sizes) and report our/their ratio");
  sub->add_flag("--compile-reference", knobs.compile_reference,
                "--reference and its torch.compile twin (reduce-overhead for student-step), compiled_ref_* fields");
}

}  // namespace chimera::cli
