#pragma once
// The numbers `chimera eval` produces, as plain structs (issue 8). An evaluation
// runner fills one EvalResults; render_report() (report.h) turns it into
// results.json, report.md and the five figures.
//
// Accuracies are kept as AccuracyCounter (counts of queries within each of
// kThresholds, and the total): counts are exact, merge across ranks by summing,
// and round-trip through JSON bit for bit; percentages are derived from them.
//
// Steps are 1-based frame indices of an episode: M_t is the memory after
// encoding frames 1..t (M_0 the initial memory), a query "at step s" is the
// (alternative) query view attached to observed frame s.
#include <torch/types.h>

#include <cstdint>
#include <string>
#include <vector>

#include "trainer/eval/accuracy.h"

namespace chimera::trainer {

// kTeacher: the LBHT; kHistory: the History Transformer baseline (no bottleneck: its memory is
// the growing frame history); kChimera / kKinaema: the recurrent student with / without distillation.
enum class ModelKind { kTeacher, kChimera, kKinaema, kHistory };

// "teacher" | "chimera" | "kinaema" | "history" (the JSON spelling); the reverse throws
// std::invalid_argument naming the bad value.
std::string model_kind_name(ModelKind kind);
ModelKind parse_model_kind(const std::string& name);

bool same_counts(const AccuracyCounter& a, const AccuracyCounter& b);

// Index of the bin holding `step` for bin edges e_0 < e_1 < ... < e_n, where bin i
// is the half-open interval (e_i, e_{i+1}] (so edges {0, 40, 80} give the paper's
// "queries [t'-40, t']" cells labelled by their upper edge t'); -1 outside.
int bin_index(const std::vector<int64_t>& edges, int64_t step);

// Accuracy over query-step bins: bins[i] counts queries with step in (edges[i], edges[i+1]].
struct BinnedAccuracy {
  std::vector<int64_t> edges;         // (n+1,) strictly increasing steps
  std::vector<AccuracyCounter> bins;  // (n,)

  // Empty bins for the given edges (validated: at least 2, strictly increasing).
  static BinnedAccuracy with_edges(std::vector<int64_t> edges);
  // Adds a batch: query_steps (N,) integer steps, errors (N,) each. Queries
  // outside every bin are ignored (and returned as the count of ignored queries).
  int64_t add(const torch::Tensor& query_steps, const PoseErrors& errors);
  bool operator==(const BinnedAccuracy& o) const;
};

// Table 1 cell group: queries answered from M_{seq_len} of episodes of that length.
struct SeqLenAccuracy {
  int64_t seq_len = 0;
  AccuracyCounter accuracy;
  bool operator==(const SeqLenAccuracy& o) const { return seq_len == o.seq_len && same_counts(accuracy, o.accuracy); }
};

// Fig. 7 left: memory fixed at M_{memory_step} (the last step), queries binned by
// their step; the query age of bin i is memory_step - (its step).
struct QueryAgeCurve {
  int64_t memory_step = 0;
  BinnedAccuracy by_query_step;
  bool operator==(const QueryAgeCurve& o) const {
    return memory_step == o.memory_step && by_query_step == o.by_query_step;
  }
};

// Fig. 7 right: memory M_t for each encoded length t = steps[i], queried with
// frames <= t; accuracy[i] counts those queries.
struct EncodedLengthCurve {
  std::vector<int64_t> steps;              // (n,) increasing
  std::vector<AccuracyCounter> accuracy;   // (n,)
  bool operator==(const EncodedLengthCurve& o) const;
};

// Fig. 5: cell (i, j) = queries with step in (query_step_edges[j], query_step_edges[j+1]]
// answered from memory M_{memory_steps[i]}. Cells never filled (e.g. queries after
// the memory step) have total 0 and are drawn blank.
struct AccuracyMatrix {
  std::vector<int64_t> memory_steps;       // (n_mem,) increasing
  std::vector<int64_t> query_step_edges;   // (n_q+1,) strictly increasing
  std::vector<AccuracyCounter> cells;      // (n_mem * n_q,) row-major, row = memory step

  static AccuracyMatrix with_steps(std::vector<int64_t> memory_steps, std::vector<int64_t> query_step_edges);
  int64_t num_query_bins() const { return static_cast<int64_t>(query_step_edges.size()) - 1; }
  AccuracyCounter& at(int64_t mem_index, int64_t query_bin);
  const AccuracyCounter& at(int64_t mem_index, int64_t query_bin) const;
  // Adds a batch answered from M_{memory_steps[mem_index]}; returns the number of
  // queries outside every query bin (ignored).
  int64_t add(int64_t mem_index, const torch::Tensor& query_steps, const PoseErrors& errors);
  bool operator==(const AccuracyMatrix& o) const;
};

// Fig. 8 (paper §5 "Memory stability" / "Specialization of memory tokens").
//   N_t = ||M_t - M_{t-1}||_1 / eta,  eta = (1/T) sum_{t=1..T} ||M_t||_1  (per episode),
//   averaged over episodes: normalized_update_norm[i] is the mean N_t at t = steps[i].
//   Token change: c_b = sum_t ||M_{t,b} - M_{t-1,b}||_1 for each memory token b,
//   f_b = c_b / sum_b' c_b'; token_change_counts[k] = number of (episode, token)
//   pairs with f_b in [token_change_edges[k], token_change_edges[k+1]) (the last
//   bin also takes values >= the last edge).
//   sampling = "every_step": a recurrent memory, N_t at every t = 1..T from one
//   rollout; "prefixes": the non-causal teacher, whose B~_t is recomputed from
//   o_1..o_t, so N_t = ||B~_t - B~_{t-1}||_1 / eta only at sampled steps t (the
//   memory grid), eta the mean ||B~||_1 over the prefixes computed (no histogram).
// See MemoryStabilityAccumulator for the computation from memory trajectories.
struct MemoryStability {
  std::string sampling = "every_step";          // "every_step" | "prefixes"
  std::vector<int64_t> steps;                   // (T,) or the sampled steps
  std::vector<double> normalized_update_norm;   // (T,) dimensionless
  int64_t episodes = 0;                         // episodes averaged into N_t
  int64_t tokens = 0;                           // memory tokens per episode (B)
  std::vector<double> token_change_edges;       // (k+1,) fractions of total change
  std::vector<int64_t> token_change_counts;     // (k,)
  int64_t token_change_episodes = 0;
  bool empty() const { return steps.empty() && token_change_counts.empty(); }
  bool operator==(const MemoryStability& o) const;
};

// One evaluated checkpoint. Any analysis may be left empty (not computed); the
// report then says so and the figure omits that model.
struct ModelResult {
  std::string name;                  // display name, e.g. "Chimera (ours)"
  ModelKind kind = ModelKind::kChimera;
  std::string checkpoint_path;
  std::string checkpoint_sha256;     // 64 lowercase hex digits of the checkpoint file
  int64_t memory_values = 0;         // size of M_t / B~_t in values, e.g. 20*3072 = 61440
  std::vector<SeqLenAccuracy> table; // one per EvalSettings::seq_lens (Table 1)
  QueryAgeCurve query_age;           // Fig. 7 left
  EncodedLengthCurve encoded_length; // Fig. 7 right
  AccuracyMatrix matrix;             // Fig. 5
  MemoryStability stability;         // Fig. 8

  // The table entry for seq_len, or nullptr.
  const SeqLenAccuracy* table_entry(int64_t seq_len) const;
  bool operator==(const ModelResult& o) const;
};

// What was evaluated, how (stored so results.json is self-describing).
struct EvalSettings {
  std::string split = "test";             // scene split, e.g. "test" | "val"
  std::string data_path;                  // episodes directory or file
  std::vector<int64_t> seq_lens{200, 800};
  std::string query_kind = "alternative"; // "alternative" | "observed"
  int64_t episodes = 0;                   // episodes per sequence length
  int64_t world_size = 1;                 // ranks that ran the evaluation
  std::string device;                     // e.g. "NVIDIA H100 80GB HBM3", "cpu (2 threads)"; "" = not recorded
  std::string precision;                  // the student rollout's weights: "fp32" | "bf16"; "" = not recorded
  uint64_t seed = 0;
  std::string resolved_config;            // the resolved config (YAML text)
  bool operator==(const EvalSettings& o) const;
};

struct EvalResults {
  std::string chimera_version;  // filled by render_report when empty
  std::string created_utc;      // ISO-8601, filled by render_report when empty
  EvalSettings settings;
  std::vector<ModelResult> models;
  bool operator==(const EvalResults& o) const;
};

}  // namespace chimera::trainer
