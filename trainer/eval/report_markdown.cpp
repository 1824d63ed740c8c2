#include "trainer/eval/report_markdown.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

namespace chimera::trainer {
namespace {

// Threshold labels as the paper prints them, aligned with kThresholds.
constexpr std::array<const char*, 3> kThresholdLabels = {"1m/10°", "1m/90°", "2m/90°"};

std::string cell(const char* text) {
  std::string out;
  for (const char* p = text; *p; ++p) {
    if (*p == '|') out += '\\';
    out += *p == '\n' ? ' ' : *p;
  }
  return out;
}
std::string cell(const std::string& s) { return cell(s.c_str()); }

std::string fixed1(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f", v);
  return buf;
}

int kind_rank(ModelKind k) {
  switch (k) {
    case ModelKind::kTeacher: return 0;
    case ModelKind::kHistory: return 1;
    case ModelKind::kKinaema: return 2;
    case ModelKind::kChimera: return 3;
  }
  return 4;
}

// The LBHT and the History Transformer attend over the observation history.
bool sees_history(ModelKind k) { return k == ModelKind::kTeacher || k == ModelKind::kHistory; }

std::string model_label(const ModelResult& m) {
  std::string label = cell(m.name);
  if (sees_history(m.kind)) label += " *(not comparable)*";
  return label;
}

}  // namespace

const std::array<FigureSpec, 5>& figure_specs() {
  static const std::array<FigureSpec, 5> specs = {{
      {"fig1_accuracy_vs_query_age.png",
       "Mem-RPE accuracy (2m/90°) as a function of the query step, memory fixed at the last step `M_T` "
       "(query age = `T − step`; paper Fig. 7 left)."},
      {"fig2_accuracy_vs_encoded_length.png",
       "Mem-RPE accuracy (2m/90°) of memory `M_t` as a function of the encoded sequence length `t`, queried "
       "with frames `≤ t` (paper Fig. 7 right)."},
      {"fig3_accuracy_matrix.png",
       "Accuracy (2m/90°) for memory step `t` (rows) and query step bin `t'` (columns): cell `(t, t')` holds "
       "the queries of the bin ending at `t'` answered from `M_t`; blank cells have no queries. With a Chimera "
       "and a Kinaema model on one grid, a last panel holds Chimera − Kinaema in points (blue: Chimera ahead; "
       "paper Fig. 5)."},
      {"fig4_memory_stability.png",
       "Memory stability: normalized memory update norm `N_t = ‖M_t − M_{t−1}‖₁ / η`, `η = mean_t ‖M_t‖₁` per "
       "episode, averaged over the episodes of the longest sequence length (paper Fig. 8 left). The recurrent "
       "students (lines) are measured at every step of one rollout. The teacher (points) has no running memory: "
       "its bottleneck `B̃_t` is recomputed from the whole prefix `o_1..o_t`, so its `N_t = ‖B̃_t − B̃_{t−1}‖₁ / η` "
       "compares the bottlenecks of two prefixes one frame apart, at the memory grid steps only, with `η` the mean "
       "`‖B̃‖₁` of those prefixes. It says how much one more frame changes what the teacher summarizes, the target "
       "the distilled student's `M_t` is trained to follow."},
      {"fig5_token_change_histogram.png",
       "Specialization of memory tokens: histogram of each token's change accumulated over a trajectory, "
       "normalized by the total change of all tokens (uniform updating puts every token at `1/B`; paper Fig. 8 "
       "right). Students only: the teacher's bottleneck tokens are not a trajectory one can sum over."},
  }};
  return specs;
}

std::string format_memory_size(int64_t values) {
  if (values < 1000) return std::to_string(values);
  const double k = static_cast<double>(values) / 1000.0;
  const auto tenths = static_cast<int64_t>(std::llround(k * 10.0));
  std::string whole = std::to_string(tenths / 10);
  for (int pos = static_cast<int>(whole.size()) - 3; pos > 0; pos -= 3) whole.insert(static_cast<size_t>(pos), ",");
  return whole + "." + std::to_string(tenths % 10) + "k";
}

std::vector<const ModelResult*> models_in_table_order(const EvalResults& results) {
  std::vector<const ModelResult*> order;
  for (const auto& m : results.models) order.push_back(&m);
  std::stable_sort(order.begin(), order.end(),
                   [](const ModelResult* a, const ModelResult* b) { return kind_rank(a->kind) < kind_rank(b->kind); });
  return order;
}

std::string accuracy_table_markdown(const EvalResults& r) {
  const auto order = models_in_table_order(r);
  const auto& lens = r.settings.seq_lens;
  std::ostringstream md;
  md << "| Model | Obs hist | Mem size |";
  for (auto len : lens)
    for (const auto* label : kThresholdLabels) md << " " << len << ": " << label << " |";
  md << "\n|:--|:-:|--:|";
  for (size_t i = 0; i < lens.size() * kThresholdLabels.size(); ++i) md << "--:|";
  md << "\n";
  for (const auto* m : order) {
    md << "| " << model_label(*m) << " | " << (sees_history(m->kind) ? "yes" : "no") << " | "
       << format_memory_size(m->memory_values) << " |";
    for (auto len : lens) {
      const auto* e = m->table_entry(len);
      const auto p = e ? e->accuracy.percent() : std::array<double, 3>{};
      for (size_t i = 0; i < kThresholdLabels.size(); ++i)
        md << " " << (e && e->accuracy.total > 0 ? fixed1(p[i]) : std::string("–")) << " |";
    }
    md << "\n";
  }
  return md.str();
}

std::string report_markdown(const EvalResults& r, const std::string& figures_dir) {
  const auto order = models_in_table_order(r);
  const auto& lens = r.settings.seq_lens;
  std::ostringstream md;
  md << "# Chimera evaluation report\n\n";
  md << "Mem-RPE accuracies (%) on the **" << cell(r.settings.split) << "** split, " << cell(r.settings.query_kind)
     << " queries, " << r.settings.episodes << " episodes per sequence length";
  if (!r.created_utc.empty()) md << "; evaluated " << r.created_utc;
  if (!r.chimera_version.empty()) md << " with chimera " << r.chimera_version;
  if (!r.settings.device.empty()) md << " on " << cell(r.settings.device);
  if (!r.settings.precision.empty()) md << " (student rollout in " << r.settings.precision << ")";
  md << ". A query is correct when its translation error is below d metres and its rotation error below a degrees.\n\n";

  // Table 1: pipe tables have one header row, so the column group (sequence
  // length) is spelled into each accuracy header: "200: 1m/10°".
  md << "## Table 1: Mem-RPE accuracy (%)\n\n";
  md << accuracy_table_markdown(r);
  md << "\nColumn groups: sequence length ";
  for (size_t i = 0; i < lens.size(); ++i) md << (i ? " | " : "") << lens[i];
  md << ". The teacher (LBHT) attends over the observation history and is not comparable with the recurrent "
        "models. Mem size = values in the memory (B × E)";
  if (std::any_of(order.begin(), order.end(), [](const ModelResult* m) { return m->kind == ModelKind::kHistory; }))
    md << "; the History Transformer keeps every frame token, T × E at the longest length";
  md << ".\n\n";

  md << "Queries per cell:\n\n| Model |";
  for (auto len : lens) md << " seq len " << len << " |";
  md << "\n|:--|";
  for (size_t i = 0; i < lens.size(); ++i) md << "--:|";
  md << "\n";
  for (const auto* m : order) {
    md << "| " << cell(m->name) << " |";
    for (auto len : lens) {
      const auto* e = m->table_entry(len);
      md << " " << (e ? std::to_string(e->accuracy.total) : std::string("–")) << " |";
    }
    md << "\n";
  }

  md << "\n## Checkpoints\n\n| Model | Kind | Checkpoint | SHA-256 |\n|:--|:--|:--|:--|\n";
  for (const auto* m : order)
    md << "| " << cell(m->name) << " | " << model_kind_name(m->kind) << " | `" << cell(m->checkpoint_path) << "` | `"
       << cell(m->checkpoint_sha256) << "` |\n";

  md << "\n## Figures\n\n";
  const auto& specs = figure_specs();
  const char* titles[] = {"Accuracy vs query age", "Accuracy vs encoded sequence length", "Accuracy matrix",
                          "Memory stability", "Token change histogram"};
  for (size_t i = 0; i < specs.size(); ++i) {
    md << "### Figure " << i + 1 << ": " << titles[i] << "\n\n";
    md << "![" << titles[i] << "](" << figures_dir << "/" << specs[i].file << ")\n\n";
    md << "*Figure " << i + 1 << ": " << specs[i].caption << "*\n\n";
  }
  // Say what is missing rather than leaving a model silently out of a figure.
  std::ostringstream missing;
  for (const auto* m : order) {
    std::vector<std::string> none;
    if (m->query_age.by_query_step.bins.empty()) none.push_back("query age");
    if (m->encoded_length.steps.empty()) none.push_back("encoded length");
    if (m->matrix.cells.empty()) none.push_back("accuracy matrix");
    if (m->kind == ModelKind::kHistory) {
      none.push_back("N_t and token change (its memory, the frame history, grows with t)");
    } else {
      if (m->stability.steps.empty()) none.push_back("N_t");
      if (m->stability.token_change_counts.empty() && m->kind != ModelKind::kTeacher) none.push_back("token change");
    }
    if (none.empty()) continue;
    missing << "- " << cell(m->name) << ": ";
    for (size_t i = 0; i < none.size(); ++i) missing << (i ? ", " : "") << none[i];
    missing << "\n";
  }
  if (!missing.str().empty()) md << "Not computed (absent from the figures):\n\n" << missing.str() << "\n";
  md << "All numbers, with the evaluation config, are in `results.json`.\n";
  return md.str();
}

}  // namespace chimera::trainer
