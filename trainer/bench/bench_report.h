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

 private:
  std::vector<Record> records_;
};

struct BenchArgs {
  config::Config config;
  int repeats = 5;  // timed repetitions after warm-up; medians are reported
  int warmup = 2;
};

// Median of a list of samples (the figure every case reports).
double median(std::vector<double> samples);

// The cases; each appends its records to the report.
void bench_simulate(const BenchArgs& args, Report& report);

}  // namespace chimera::bench
