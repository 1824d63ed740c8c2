#include "trainer/eval/eval_results.h"

#include <torch/torch.h>

#include <stdexcept>

namespace chimera::trainer {

std::string model_kind_name(ModelKind kind) {
  switch (kind) {
    case ModelKind::kTeacher: return "teacher";
    case ModelKind::kChimera: return "chimera";
    case ModelKind::kKinaema: return "kinaema";
    case ModelKind::kHistory: return "history";
  }
  return "chimera";
}

ModelKind parse_model_kind(const std::string& name) {
  if (name == "teacher") return ModelKind::kTeacher;
  if (name == "chimera") return ModelKind::kChimera;
  if (name == "kinaema") return ModelKind::kKinaema;
  if (name == "history") return ModelKind::kHistory;
  throw std::invalid_argument("unknown model kind '" + name + "' (expected teacher | chimera | kinaema | history)");
}

bool same_counts(const AccuracyCounter& a, const AccuracyCounter& b) {
  return a.within == b.within && a.total == b.total;
}

static bool same_counts(const std::vector<AccuracyCounter>& a, const std::vector<AccuracyCounter>& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i)
    if (!same_counts(a[i], b[i])) return false;
  return true;
}

static void check_edges(const std::vector<int64_t>& edges, const char* what) {
  if (edges.size() < 2) throw std::invalid_argument(std::string(what) + ": need at least 2 bin edges");
  for (size_t i = 1; i < edges.size(); ++i)
    if (edges[i] <= edges[i - 1]) throw std::invalid_argument(std::string(what) + ": bin edges must increase strictly");
}

int bin_index(const std::vector<int64_t>& edges, int64_t step) {
  if (edges.size() < 2 || step <= edges.front() || step > edges.back()) return -1;
  // upper_bound-style search: first edge >= step closes the bin.
  size_t hi = 1;
  while (edges[hi] < step) ++hi;
  return static_cast<int>(hi - 1);
}

// Adds the queries of `errors` whose step lies in each bin of `edges` to counters[bin].
static int64_t add_binned(const std::vector<int64_t>& edges, std::vector<AccuracyCounter>& counters,
                          const torch::Tensor& query_steps, const PoseErrors& errors) {
  TORCH_CHECK(query_steps.dim() == 1 && query_steps.size(0) == errors.translation_m.size(0),
              "binned accuracy: query_steps must be (N,) like the errors");
  const auto steps = query_steps.to(torch::kCPU, torch::kInt64);
  const auto t_err = errors.translation_m.to(torch::kCPU);
  const auto r_err = errors.rotation_deg.to(torch::kCPU);
  int64_t used = 0;
  for (size_t i = 0; i + 1 < edges.size(); ++i) {
    const auto mask = steps.gt(edges[i]) & steps.le(edges[i + 1]);
    const int64_t n = mask.sum().item<int64_t>();
    if (n == 0) continue;
    counters[i].add(PoseErrors{t_err.masked_select(mask), r_err.masked_select(mask)});
    used += n;
  }
  return steps.numel() - used;
}

BinnedAccuracy BinnedAccuracy::with_edges(std::vector<int64_t> edges) {
  check_edges(edges, "BinnedAccuracy");
  BinnedAccuracy b;
  b.bins.resize(edges.size() - 1);
  b.edges = std::move(edges);
  return b;
}

int64_t BinnedAccuracy::add(const torch::Tensor& query_steps, const PoseErrors& errors) {
  TORCH_CHECK(bins.size() + 1 == edges.size(), "BinnedAccuracy: bins/edges mismatch (use with_edges)");
  return add_binned(edges, bins, query_steps, errors);
}

bool BinnedAccuracy::operator==(const BinnedAccuracy& o) const { return edges == o.edges && same_counts(bins, o.bins); }

bool EncodedLengthCurve::operator==(const EncodedLengthCurve& o) const {
  return steps == o.steps && same_counts(accuracy, o.accuracy);
}

AccuracyMatrix AccuracyMatrix::with_steps(std::vector<int64_t> memory_steps, std::vector<int64_t> query_step_edges) {
  check_edges(query_step_edges, "AccuracyMatrix");
  AccuracyMatrix m;
  m.cells.resize(memory_steps.size() * (query_step_edges.size() - 1));
  m.memory_steps = std::move(memory_steps);
  m.query_step_edges = std::move(query_step_edges);
  return m;
}

AccuracyCounter& AccuracyMatrix::at(int64_t mem_index, int64_t query_bin) {
  return const_cast<AccuracyCounter&>(static_cast<const AccuracyMatrix&>(*this).at(mem_index, query_bin));
}

const AccuracyCounter& AccuracyMatrix::at(int64_t mem_index, int64_t query_bin) const {
  TORCH_CHECK(mem_index >= 0 && mem_index < static_cast<int64_t>(memory_steps.size()) && query_bin >= 0 &&
                  query_bin < num_query_bins(),
              "AccuracyMatrix: cell (", mem_index, ", ", query_bin, ") out of range");
  return cells.at(static_cast<size_t>(mem_index * num_query_bins() + query_bin));
}

int64_t AccuracyMatrix::add(int64_t mem_index, const torch::Tensor& query_steps, const PoseErrors& errors) {
  TORCH_CHECK(mem_index >= 0 && mem_index < static_cast<int64_t>(memory_steps.size()),
              "AccuracyMatrix: memory index out of range");
  std::vector<AccuracyCounter> row(cells.begin() + mem_index * num_query_bins(),
                                   cells.begin() + (mem_index + 1) * num_query_bins());
  const int64_t ignored = add_binned(query_step_edges, row, query_steps, errors);
  std::copy(row.begin(), row.end(), cells.begin() + mem_index * num_query_bins());
  return ignored;
}

bool AccuracyMatrix::operator==(const AccuracyMatrix& o) const {
  return memory_steps == o.memory_steps && query_step_edges == o.query_step_edges && same_counts(cells, o.cells);
}

bool MemoryStability::operator==(const MemoryStability& o) const {
  return sampling == o.sampling && steps == o.steps && normalized_update_norm == o.normalized_update_norm &&
         episodes == o.episodes &&
         tokens == o.tokens && token_change_edges == o.token_change_edges &&
         token_change_counts == o.token_change_counts && token_change_episodes == o.token_change_episodes;
}

const SeqLenAccuracy* ModelResult::table_entry(int64_t seq_len) const {
  for (const auto& e : table)
    if (e.seq_len == seq_len) return &e;
  return nullptr;
}

bool ModelResult::operator==(const ModelResult& o) const {
  return name == o.name && kind == o.kind && checkpoint_path == o.checkpoint_path &&
         checkpoint_sha256 == o.checkpoint_sha256 && memory_values == o.memory_values && table == o.table &&
         query_age == o.query_age && encoded_length == o.encoded_length && matrix == o.matrix &&
         stability == o.stability;
}

bool EvalSettings::operator==(const EvalSettings& o) const {
  return split == o.split && data_path == o.data_path && seq_lens == o.seq_lens && query_kind == o.query_kind &&
         episodes == o.episodes && world_size == o.world_size && device == o.device &&
         precision == o.precision && seed == o.seed &&
         resolved_config == o.resolved_config;
}

bool EvalResults::operator==(const EvalResults& o) const {
  return chimera_version == o.chimera_version && created_utc == o.created_utc && settings == o.settings &&
         models == o.models;
}

}  // namespace chimera::trainer
