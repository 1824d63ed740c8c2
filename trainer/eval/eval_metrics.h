#pragma once
// Table 1 of one evaluated model as chimera_eval_accuracy (a fraction per threshold and sequence
// length), so the dashboard's eval panel shows what report.md shows.
#include "trainer/eval/eval_results.h"

namespace chimera::monitoring {
class TrainingMetrics;
}

namespace chimera::trainer {

// Cells without a counted query are left out (no 0 that reads as a measured accuracy).
void report_eval_accuracy(const ModelResult& result, monitoring::TrainingMetrics& metrics);

}  // namespace chimera::trainer
