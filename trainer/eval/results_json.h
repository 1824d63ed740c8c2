#pragma once
// results.json: every number of an evaluation (schema "chimera.eval_results",
// version 1; layout documented in results_json.cpp). Accuracies are stored as
// counts (exact) plus the derived percentages, which the reader recomputes.
#include <string>

#include "trainer/eval/eval_results.h"

namespace chimera::trainer {

std::string results_to_json_text(const EvalResults& results);
EvalResults results_from_json_text(const std::string& text, const std::string& origin = "results.json");

// Writes atomically (temp file + rename); errors name the path.
void write_results_json(const EvalResults& results, const std::string& path);
EvalResults read_results_json(const std::string& path);

}  // namespace chimera::trainer
