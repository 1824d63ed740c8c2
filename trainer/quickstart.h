#pragma once
// `chimera quickstart`: the whole pipeline on a CPU-sized config, end to end,
// into one run directory:
//   <out>/data/{train,test}.h5      simulate (test: held-out scenes, test-shift motion,
//                                   episodes as long as the longest eval length)
//   <out>/teacher/                  train-teacher
//   <out>/chimera/                  distill (lambda = distill.weight, live teacher)
//   <out>/kinaema/                  distill with lambda = 0 (the baseline)
//   <out>/eval/                     eval of all three: report.md, results.json, figures
// and prints the comparison table. Every training stage resumes (checkpoint.resume=auto),
// so running it again with the same --out continues where it stopped.
#include <string>

#include "trainer/config/config.h"

namespace chimera::trainer {

int run_quickstart(const config::Config& config, const std::string& out_dir);

}  // namespace chimera::trainer
