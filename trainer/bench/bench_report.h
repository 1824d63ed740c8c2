#pragma once
// What a benchmark case reports: named records of numbers and strings, printed
// as an aligned table or as JSON (`chimera bench --json`). Benchmarks never
// assert: they measure and print.
#include <map>
#include <ostream>
#include <string>
#include <variant>
#include <vector>

#include "trainer/config/config.h"

namespace chimera::bench {

using Value = std::variant<double, int64_t, std::string>;

// One measured configuration of a case, e.g. {case: student-step, batch: 1, median_ms: 0.7}.
struct Record {
  std::vector<std::pair<std::string, Value>> fields;
  Record& set(const std::string& key, Value value) {
    fields.emplace_back(key, std::move(value));
    return *this;
  }
  // The value of `key`, or nullptr.
  const Value* find(const std::string& key) const {
    for (const auto& f : fields)
      if (f.first == key) return &f.second;
    return nullptr;
  }
};

class Report {
 public:
  Record& add(const std::string& case_name) {
    records_.emplace_back();
    return records_.back().set("case", case_name);
  }
  void print_table(std::ostream& os) const;
  void print_json(std::ostream& os) const;
  const std::vector<Record>& records() const { return records_; }
  std::vector<Record>& records() { return records_; }

 private:
  std::vector<Record> records_;
};

struct BenchArgs {
  config::Config config;
  int repeats = 5;  // timed repetitions after warm-up; medians are reported
  int warmup = 2;
  // Model-bench knobs (student-step, teacher-train, student-train, scaling); sizes come from
  // `config` (model.*, data.image_size), these only pick the measured points.
  std::string device = "";             // cpu | cuda | "" = train.device (auto: CUDA when present)
  std::vector<int64_t> batch_sizes;    // empty = the case's default
  std::vector<int64_t> lengths;        // sequence lengths T; empty = the case's default
  int64_t queries = 16;                // query images per sequence (teacher) / per segment (student)
  double bandwidth = 3.35e12;          // HBM bytes/s for the weight-bandwidth limit (H100 SXM)
  double peak_flops = 989e12;          // dense bf16 FLOP/s for MFU (H100 SXM)
  bool graph = true;                   // student-step / scaling: also time the CUDA-graph step
  bool bf16_weights = true;            // student-step / scaling graph: bf16 weight copy (CUDA + bf16)
  bool reference = false;              // also run bench/reference (PyTorch eager) and report ratios
  bool compile_reference = false;      // the reference's torch.compile twin too (compiled_ref_* fields)
  std::string profile;                 // teacher-train / student-train: profile one more step into this
                                       // folder (trainer/bench/step_profiler.h); "" = off
};

// Median of a list of samples (the figure every case reports).
double median(std::vector<double> samples);

// The cases; each appends its records to the report.
void bench_simulate(const BenchArgs& args, Report& report);
void bench_loader(const BenchArgs& args, Report& report);  // the teacher's batch loader on data.train
// Model benchmarks (trainer/bench/bench_<case>.cpp; shared helpers in bench_util.h).
void bench_student_step(const BenchArgs& args, Report& report);
void bench_teacher_train(const BenchArgs& args, Report& report);
void bench_student_train(const BenchArgs& args, Report& report);
void bench_scaling(const BenchArgs& args, Report& report);
void bench_scaling_dp(const BenchArgs& args, Report& report);  // run under mpirun: one rank per GPU

}  // namespace chimera::bench
