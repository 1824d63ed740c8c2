#pragma once
// The output side of `chimera eval`: results.json, report.md and the five PNG
// figures (rendered by trainer/eval/plot_report.py with matplotlib).
//
// out_dir/results.json, out_dir/report.md, out_dir/figures/fig*.png
#include <string>

#include "trainer/eval/eval_results.h"

namespace chimera::trainer {

// Path of plot_report.py: $CHIMERA_PLOT_SCRIPT if set, else where common::resource_path finds
// trainer/eval/plot_report.py (installed or in the source tree; throws when it does not exist).
std::string plot_script_path();

// Runs `python3 plot_report.py results_json figures_dir`. Throws std::runtime_error
// naming what is missing (python3, matplotlib, the script) or the script's error
// output.
void render_figures(const std::string& results_json, const std::string& figures_dir);

// Writes everything (creating out_dir); fills chimera_version / created_utc
// in the written copy when empty. Returns the path of report.md.
std::string render_report(const EvalResults& results, const std::string& out_dir);

}  // namespace chimera::trainer
