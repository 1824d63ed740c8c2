#pragma once
// report.md: the paper's Table 1 layout (rows = models with memory size, column
// groups = sequence lengths, each with the three accuracies), the query counts,
// the evaluated checkpoints and the five figures with captions.
#include <array>
#include <string>

#include "trainer/eval/eval_results.h"

namespace chimera::trainer {

// The five figures, in report order; plot_report.py writes the same file names
// (keep the two lists in sync).
struct FigureSpec {
  const char* file;     // relative to the figures directory
  const char* caption;  // what the figure shows, for report.md
};
const std::array<FigureSpec, 5>& figure_specs();

// "61.4k" for 61440, "2,359.3k" for 2359296, "512" below 1000 (the paper's style).
std::string format_memory_size(int64_t values);

// Models in table order: teacher(s) first, then Kinaema, then Chimera; stable otherwise.
std::vector<const ModelResult*> models_in_table_order(const EvalResults& results);

// The Table 1 rows alone (a Markdown pipe table), as report.md and `chimera quickstart` print it.
std::string accuracy_table_markdown(const EvalResults& results);

// figures_dir: path of the figures relative to report.md (e.g. "figures").
std::string report_markdown(const EvalResults& results, const std::string& figures_dir = "figures");

}  // namespace chimera::trainer
