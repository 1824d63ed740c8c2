// results.json layout (version 1):
// {
//   "schema": "chimera.eval_results", "version": 1,
//   "chimera_version": "0.1.0", "created_utc": "2025-01-01T00:00:00Z",
//   "thresholds": [{"name": "1m_10deg", "metres": 1.0, "degrees": 10.0}, ...],   // = kThresholds
//   "settings": {"split", "data_path", "seq_lens": [200, 800], "query_kind", "episodes",
//                "world_size", "device", "precision", "seed", "resolved_config"},
//                ("device" and "precision" are newer: files without them read as "")
//   "models": [{
//     "name", "kind": "teacher|history|chimera|kinaema", "checkpoint": {"path", "sha256"}, "memory_values",
//     "table": [{"seq_len": 200, "accuracy": ACC}, ...],
//     "query_age": {"memory_step": 800, "query_step_edges": [..n+1], "bins": [ACC x n]},
//     "encoded_length": {"steps": [..n], "accuracy": [ACC x n]},
//     "matrix": {"memory_steps": [..m], "query_step_edges": [..n+1], "cells": [[ACC x n] x m]},
//     "stability": {"sampling": "every_step|prefixes", "steps": [..T], "normalized_update_norm": [..T], "episodes", "tokens",
//                   "token_change_edges": [..k+1], "token_change_counts": [..k], "token_change_episodes"}
//   }]
// }
// ACC = {"within": [n_1m10, n_1m90, n_2m90], "total": N, "percent": [p_1m10, p_1m90, p_2m90]}
// (percent in [0, 100], null in a cell without queries; informative only: the reader recomputes it
// from the counts).
#include "trainer/eval/results_json.h"

#include <nlohmann/json.hpp>

#include <cstdio>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace chimera::trainer {
namespace {

using nlohmann::json;
constexpr const char* kSchema = "chimera.eval_results";
constexpr int kVersion = 1;

json acc_to_json(const AccuracyCounter& c) {
  const auto p = c.percent();
  // An empty cell has no accuracy: null, not a 0.0 that reads as one.
  const json percent = c.total > 0 ? json::array({p[0], p[1], p[2]}) : json::array({nullptr, nullptr, nullptr});
  return json{{"within", json::array({c.within[0], c.within[1], c.within[2]})}, {"total", c.total}, {"percent", percent}};
}

AccuracyCounter acc_from_json(const json& j) {
  AccuracyCounter c;
  const auto& w = j.at("within");
  if (!w.is_array() || w.size() != kThresholds.size())
    throw std::invalid_argument("'within' must hold one count per threshold");
  for (size_t i = 0; i < kThresholds.size(); ++i) c.within[i] = w.at(i).get<int64_t>();
  c.total = j.at("total").get<int64_t>();
  return c;
}

json accs_to_json(const std::vector<AccuracyCounter>& v) {
  json a = json::array();
  for (const auto& c : v) a.push_back(acc_to_json(c));
  return a;
}

std::vector<AccuracyCounter> accs_from_json(const json& j) {
  std::vector<AccuracyCounter> v;
  for (const auto& e : j) v.push_back(acc_from_json(e));
  return v;
}

json model_to_json(const ModelResult& m) {
  json table = json::array();
  for (const auto& e : m.table) table.push_back({{"seq_len", e.seq_len}, {"accuracy", acc_to_json(e.accuracy)}});
  json cells = json::array();
  const int64_t nq = m.matrix.num_query_bins();
  for (size_t i = 0; i < m.matrix.memory_steps.size(); ++i) {
    json row = json::array();
    for (int64_t j = 0; j < nq; ++j) row.push_back(acc_to_json(m.matrix.at(static_cast<int64_t>(i), j)));
    cells.push_back(row);
  }
  const auto& s = m.stability;
  return json{
      {"name", m.name},
      {"kind", model_kind_name(m.kind)},
      {"checkpoint", {{"path", m.checkpoint_path}, {"sha256", m.checkpoint_sha256}}},
      {"memory_values", m.memory_values},
      {"table", table},
      {"query_age",
       {{"memory_step", m.query_age.memory_step},
        {"query_step_edges", m.query_age.by_query_step.edges},
        {"bins", accs_to_json(m.query_age.by_query_step.bins)}}},
      {"encoded_length", {{"steps", m.encoded_length.steps}, {"accuracy", accs_to_json(m.encoded_length.accuracy)}}},
      {"matrix",
       {{"memory_steps", m.matrix.memory_steps}, {"query_step_edges", m.matrix.query_step_edges}, {"cells", cells}}},
      {"stability",
       {{"sampling", s.sampling},
        {"steps", s.steps},
        {"normalized_update_norm", s.normalized_update_norm},
        {"episodes", s.episodes},
        {"tokens", s.tokens},
        {"token_change_edges", s.token_change_edges},
        {"token_change_counts", s.token_change_counts},
        {"token_change_episodes", s.token_change_episodes}}},
  };
}

template <class T>
std::vector<T> vec(const json& j) {
  return j.get<std::vector<T>>();
}

void check_same_size(size_t a, size_t b, const char* what) {
  if (a != b) throw std::invalid_argument(std::string(what) + ": lengths disagree");
}

ModelResult model_from_json(const json& j) {
  ModelResult m;
  m.name = j.at("name").get<std::string>();
  m.kind = parse_model_kind(j.at("kind").get<std::string>());
  m.checkpoint_path = j.at("checkpoint").at("path").get<std::string>();
  m.checkpoint_sha256 = j.at("checkpoint").at("sha256").get<std::string>();
  m.memory_values = j.at("memory_values").get<int64_t>();
  for (const auto& e : j.at("table")) m.table.push_back({e.at("seq_len").get<int64_t>(), acc_from_json(e.at("accuracy"))});

  const auto& qa = j.at("query_age");
  m.query_age.memory_step = qa.at("memory_step").get<int64_t>();
  m.query_age.by_query_step.edges = vec<int64_t>(qa.at("query_step_edges"));
  m.query_age.by_query_step.bins = accs_from_json(qa.at("bins"));
  if (!m.query_age.by_query_step.bins.empty() || !m.query_age.by_query_step.edges.empty())
    check_same_size(m.query_age.by_query_step.bins.size() + 1, m.query_age.by_query_step.edges.size(), "query_age");

  const auto& el = j.at("encoded_length");
  m.encoded_length.steps = vec<int64_t>(el.at("steps"));
  m.encoded_length.accuracy = accs_from_json(el.at("accuracy"));
  check_same_size(m.encoded_length.steps.size(), m.encoded_length.accuracy.size(), "encoded_length");

  const auto& mx = j.at("matrix");
  m.matrix.memory_steps = vec<int64_t>(mx.at("memory_steps"));
  m.matrix.query_step_edges = vec<int64_t>(mx.at("query_step_edges"));
  const auto& rows = mx.at("cells");
  check_same_size(rows.size(), m.matrix.memory_steps.size(), "matrix.cells rows");
  for (const auto& row : rows) {
    check_same_size(row.size() + 1, m.matrix.query_step_edges.size(), "matrix.cells columns");
    for (const auto& c : row) m.matrix.cells.push_back(acc_from_json(c));
  }

  const auto& st = j.at("stability");
  auto& s = m.stability;
  s.sampling = st.value("sampling", std::string("every_step"));  // absent in files written before it existed
  if (s.sampling != "every_step" && s.sampling != "prefixes")
    throw std::invalid_argument("stability.sampling must be every_step or prefixes, not '" + s.sampling +
                                "'");
  s.steps = vec<int64_t>(st.at("steps"));
  s.normalized_update_norm = vec<double>(st.at("normalized_update_norm"));
  check_same_size(s.steps.size(), s.normalized_update_norm.size(), "stability N_t");
  s.episodes = st.at("episodes").get<int64_t>();
  s.tokens = st.at("tokens").get<int64_t>();
  s.token_change_edges = vec<double>(st.at("token_change_edges"));
  s.token_change_counts = vec<int64_t>(st.at("token_change_counts"));
  if (!s.token_change_counts.empty() || !s.token_change_edges.empty())
    check_same_size(s.token_change_counts.size() + 1, s.token_change_edges.size(), "stability token histogram");
  s.token_change_episodes = st.at("token_change_episodes").get<int64_t>();
  return m;
}

}  // namespace

std::string results_to_json_text(const EvalResults& r) {
  json thresholds = json::array();
  for (const auto& t : kThresholds) thresholds.push_back({{"name", t.name}, {"metres", t.metres}, {"degrees", t.degrees}});
  const auto& s = r.settings;
  json models = json::array();
  for (const auto& m : r.models) models.push_back(model_to_json(m));
  const json j = {
      {"schema", kSchema},
      {"version", kVersion},
      {"chimera_version", r.chimera_version},
      {"created_utc", r.created_utc},
      {"thresholds", thresholds},
      {"settings",
       {{"split", s.split},
        {"data_path", s.data_path},
        {"seq_lens", s.seq_lens},
        {"query_kind", s.query_kind},
        {"episodes", s.episodes},
        {"world_size", s.world_size},
        {"device", s.device},
        {"precision", s.precision},
        {"seed", s.seed},
        {"resolved_config", s.resolved_config}}},
      {"models", models},
  };
  return j.dump(1) + "\n";
}

EvalResults results_from_json_text(const std::string& text, const std::string& origin) {
  try {
    const json j = json::parse(text);
    if (j.at("schema").get<std::string>() != kSchema)
      throw std::invalid_argument("schema is not '" + std::string(kSchema) + "'");
    if (j.at("version").get<int>() != kVersion)
      throw std::invalid_argument("unsupported version " + std::to_string(j.at("version").get<int>()));
    const auto& th = j.at("thresholds");
    if (th.size() != kThresholds.size()) throw std::invalid_argument("thresholds differ from this build's");
    for (size_t i = 0; i < kThresholds.size(); ++i)
      if (th.at(i).at("name").get<std::string>() != kThresholds[i].name)
        throw std::invalid_argument("thresholds differ from this build's");
    EvalResults r;
    r.chimera_version = j.at("chimera_version").get<std::string>();
    r.created_utc = j.at("created_utc").get<std::string>();
    const auto& s = j.at("settings");
    r.settings.split = s.at("split").get<std::string>();
    r.settings.data_path = s.at("data_path").get<std::string>();
    r.settings.seq_lens = vec<int64_t>(s.at("seq_lens"));
    r.settings.query_kind = s.at("query_kind").get<std::string>();
    r.settings.episodes = s.at("episodes").get<int64_t>();
    r.settings.world_size = s.at("world_size").get<int64_t>();
    r.settings.device = s.value("device", std::string());
    r.settings.precision = s.value("precision", std::string());
    r.settings.seed = s.at("seed").get<uint64_t>();
    r.settings.resolved_config = s.at("resolved_config").get<std::string>();
    const auto& models = j.at("models");
    for (size_t i = 0; i < models.size(); ++i) {
      try {
        r.models.push_back(model_from_json(models.at(i)));
      } catch (const std::exception& e) {
        throw std::invalid_argument("models[" + std::to_string(i) + "]: " + e.what());
      }
    }
    return r;
  } catch (const std::exception& e) {
    throw std::runtime_error(origin + ": invalid eval results: " + e.what());
  }
}

void write_results_json(const EvalResults& results, const std::string& path) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw std::runtime_error(path + ": cannot open for writing");
    out << results_to_json_text(results);
    out.flush();
    if (!out) throw std::runtime_error(path + ": write failed");
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) throw std::runtime_error(path + ": cannot rename from " + tmp);
}

EvalResults read_results_json(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path + ": cannot open for reading");
  std::ostringstream ss;
  ss << in.rdbuf();
  return results_from_json_text(ss.str(), path);
}

}  // namespace chimera::trainer
