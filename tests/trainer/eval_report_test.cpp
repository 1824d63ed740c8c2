// The output side of `chimera eval` (issue 8): results.json round trip, the
// Table 1 layout of report.md, the five PNG figures, predictions.h5, and the
// helpers a runner fills the structures with.
#include <gtest/gtest.h>
#include <hdf5.h>
#include <torch/torch.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <functional>
#include <fstream>
#include <sstream>

#include "checkpoints/durable_file.h"
#include "trainer/eval/eval_results.h"
#include "trainer/eval/memory_stability.h"
#include "trainer/eval/predictions_h5.h"
#include "trainer/eval/report.h"
#include "trainer/eval/report_markdown.h"
#include "trainer/eval/results_json.h"

namespace chimera::trainer {
namespace {
namespace fs = std::filesystem;
// Only fs::path is used from <filesystem>: the LibTorch wheel exports its own
// copies of the std::filesystem operations (see checkpoints/durable_file.h), so
// the tests use POSIX calls and durable::remove_tree.
using checkpoints::durable::remove_tree;

bool is_plain_file(const fs::path& p) {
  struct stat st {};
  return ::stat(p.c_str(), &st) == 0 && S_ISREG(st.st_mode);
}
bool path_exists(const fs::path& p) {
  struct stat st {};
  return ::stat(p.c_str(), &st) == 0;
}
int64_t size_of(const fs::path& p) {
  struct stat st {};
  return ::stat(p.c_str(), &st) == 0 ? static_cast<int64_t>(st.st_size) : -1;
}
void make_dir(const fs::path& p) { ASSERT_EQ(::mkdir(p.c_str(), 0755), 0) << p; }

// A fresh directory per test under $TMPDIR (or /tmp).
fs::path temp_dir(const std::string& name) {
  const char* tmp = std::getenv("TMPDIR");
  const auto dir = fs::path(tmp && *tmp ? tmp : "/tmp") /
                   ("chimera_eval_report_" + std::to_string(::getpid()) + "_" + name);
  remove_tree(dir);
  make_dir(dir);
  return dir;
}

std::string read_text(const fs::path& p) {
  std::ifstream in(p);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

AccuracyCounter counts(int64_t a, int64_t b, int64_t c, int64_t total) {
  AccuracyCounter k;
  k.within = {a, b, c};
  k.total = total;
  return k;
}

ModelResult make_model(const std::string& name, ModelKind kind, std::array<int64_t, 6> table, bool analyses = true) {
  ModelResult m;
  m.name = name;
  m.kind = kind;
  m.checkpoint_path = "/runs/" + model_kind_name(kind) + "/final.ckpt";
  m.checkpoint_sha256 = std::string(64, 'a');
  m.memory_values = 20 * 3072;
  m.table = {{200, counts(table[0], table[1], table[2], 100)}, {800, counts(table[3], table[4], table[5], 100)}};
  if (!analyses) return m;
  m.query_age.memory_step = 800;
  m.query_age.by_query_step = BinnedAccuracy::with_edges({0, 200, 400, 600, 800});
  for (int i = 0; i < 4; ++i) m.query_age.by_query_step.bins[i] = counts(i, 2 * i, 3 * i + 1, 10);
  m.encoded_length.steps = {100, 200, 400, 800};
  for (int i = 0; i < 4; ++i) m.encoded_length.accuracy.push_back(counts(5, 6, 9 - i, 10));
  m.matrix = AccuracyMatrix::with_steps({400, 800}, {0, 400, 800});
  m.matrix.at(0, 0) = counts(1, 2, 3, 4);
  m.matrix.at(1, 0) = counts(1, 1, 2, 4);
  m.matrix.at(1, 1) = counts(2, 3, 4, 4);
  for (int t = 1; t <= 800; ++t) {
    m.stability.steps.push_back(t);
    m.stability.normalized_update_norm.push_back(0.1 + 0.1 / t);  // not round in binary: exercises the JSON
  }
  m.stability.episodes = 3;
  m.stability.tokens = 20;
  m.stability.token_change_edges = {0.0, 0.05, 0.1, 0.2};
  m.stability.token_change_counts = {30, 20, 10};
  m.stability.token_change_episodes = 3;
  return m;
}

EvalResults make_results() {
  EvalResults r;
  r.chimera_version = "0.1.0";
  r.created_utc = "2025-01-02T03:04:05Z";
  r.settings.split = "val";
  r.settings.data_path = "/data/episodes";
  r.settings.episodes = 100;
  r.settings.world_size = 2;
  r.settings.device = "NVIDIA H100 80GB HBM3";
  r.settings.precision = "bf16";
  r.settings.seed = 12345678901234ULL;
  r.settings.resolved_config = "eval:\n  seq_lens: [200, 800]\n  quote: \"x|y\"\n";
  // Given out of table order: the report must put the teacher first, Chimera last.
  r.models.push_back(make_model("Chimera (ours)", ModelKind::kChimera, {36, 49, 70, 18, 25, 45}));
  r.models.push_back(make_model("LBHT (teacher)", ModelKind::kTeacher, {44, 56, 72, 16, 22, 44}));
  r.models.push_back(make_model("Kinaema", ModelKind::kKinaema, {21, 41, 63, 10, 21, 37}, /*analyses=*/false));
  return r;
}

std::pair<uint32_t, uint32_t> png_size(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  unsigned char h[24] = {};
  in.read(reinterpret_cast<char*>(h), sizeof h);
  EXPECT_EQ(in.gcount(), 24) << p;
  EXPECT_EQ(std::string(reinterpret_cast<char*>(h + 12), 4), "IHDR") << p;
  auto be32 = [&](int o) { return (uint32_t(h[o]) << 24) | (uint32_t(h[o + 1]) << 16) | (uint32_t(h[o + 2]) << 8) | h[o + 3]; };
  return {be32(16), be32(20)};
}

// Splits a Markdown table row "| a | b |" into its trimmed cells.
std::vector<std::string> row_cells(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream ss(line);
  std::string cell;
  std::getline(ss, cell, '|');  // before the first '|'
  while (std::getline(ss, cell, '|')) {
    const auto b = cell.find_first_not_of(' '), e = cell.find_last_not_of(' ');
    out.push_back(b == std::string::npos ? "" : cell.substr(b, e - b + 1));
  }
  return out;
}

std::string line_starting(const std::string& text, const std::string& prefix) {
  std::stringstream ss(text);
  std::string line;
  while (std::getline(ss, line))
    if (line.rfind(prefix, 0) == 0) return line;
  return "";
}

TEST(EvalReport, ResultsJsonRoundTrips) {
  const auto dir = temp_dir("json");
  const auto r = make_results();
  write_results_json(r, (dir / "results.json").string());
  const auto back = read_results_json((dir / "results.json").string());
  EXPECT_TRUE(back == r);
  EXPECT_EQ(results_to_json_text(back), results_to_json_text(r));
  EXPECT_NE(read_text(dir / "results.json").find("\"percent\""), std::string::npos);
  remove_tree(dir);
}

// Files written before "device" and "precision" were recorded still read, with both empty.
TEST(EvalReport, ResultsJsonWithoutDeviceOrPrecisionReads) {
  const auto dir = temp_dir("json_old");
  auto older = make_results();
  older.settings.device.clear();
  older.settings.precision.clear();
  std::string text = results_to_json_text(make_results());
  for (const std::string key : {"\"device\": \"NVIDIA H100 80GB HBM3\",", "\"precision\": \"bf16\","}) {
    const auto at = text.find(key);
    ASSERT_NE(at, std::string::npos) << key;
    text.erase(at, key.size());
  }
  std::ofstream((dir / "results.json").string()) << text;
  EXPECT_TRUE(read_results_json((dir / "results.json").string()) == older);
  EXPECT_EQ(report_markdown(older).find(" (student rollout in"), std::string::npos);
  remove_tree(dir);
}

TEST(EvalReport, ModelKindsRoundTripThroughTheirJsonNames) {
  for (ModelKind kind : {ModelKind::kTeacher, ModelKind::kHistory, ModelKind::kChimera, ModelKind::kKinaema})
    EXPECT_EQ(parse_model_kind(model_kind_name(kind)), kind) << model_kind_name(kind);
  EXPECT_EQ(model_kind_name(ModelKind::kHistory), "history");
  try {
    parse_model_kind("transformer");
    FAIL() << "expected an error";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("'transformer'"), std::string::npos) << e.what();
  }
}

TEST(EvalReport, ResultsJsonErrorsNameTheFile) {
  const auto dir = temp_dir("json_bad");
  const auto path = (dir / "results.json").string();
  std::ofstream(path) << "{\"schema\": \"chimera.eval_results\", \"version\": 1}";
  try {
    read_results_json(path);
    FAIL() << "expected an error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
  }
  EXPECT_THROW(read_results_json((dir / "missing.json").string()), std::runtime_error);
  remove_tree(dir);
}

TEST(EvalReport, MarkdownTableLaidOutLikeTable1) {
  const auto md = report_markdown(make_results());
  const auto header = row_cells(line_starting(md, "| Model | Obs hist"));
  ASSERT_EQ(header.size(), 9u);
  EXPECT_EQ(header[3], "200: 1m/10°");
  EXPECT_EQ(header[5], "200: 2m/90°");
  EXPECT_EQ(header[6], "800: 1m/10°");
  EXPECT_EQ(header[8], "800: 2m/90°");

  const auto chimera = row_cells(line_starting(md, "| Chimera (ours) | no"));
  EXPECT_EQ(chimera, (std::vector<std::string>{"Chimera (ours)", "no", "61.4k", "36.0", "49.0", "70.0", "18.0",
                                               "25.0", "45.0"}));
  const auto teacher = row_cells(line_starting(md, "| LBHT (teacher)"));
  EXPECT_EQ(teacher, (std::vector<std::string>{"LBHT (teacher) *(not comparable)*", "yes", "61.4k", "44.0", "56.0",
                                               "72.0", "16.0", "22.0", "44.0"}));
  const auto kinaema = row_cells(line_starting(md, "| Kinaema | no"));
  EXPECT_EQ(kinaema, (std::vector<std::string>{"Kinaema", "no", "61.4k", "21.0", "41.0", "63.0", "10.0", "21.0",
                                               "37.0"}));
  // Row order as in the paper: teacher, baselines, ours.
  EXPECT_LT(md.find("| LBHT (teacher)"), md.find("| Kinaema | no"));
  EXPECT_LT(md.find("| Kinaema | no"), md.find("| Chimera (ours) | no"));
  for (const auto& f : figure_specs()) EXPECT_NE(md.find(std::string("](figures/") + f.file + ")"), std::string::npos);
  EXPECT_NE(md.find("- Kinaema: query age, encoded length, accuracy matrix, N_t, token change"), std::string::npos);
  EXPECT_NE(md.find(" on NVIDIA H100 80GB HBM3 (student rollout in bf16)."), std::string::npos) << md;
}

TEST(EvalReport, MemorySizeInThePapersStyle) {
  EXPECT_EQ(format_memory_size(61440), "61.4k");
  EXPECT_EQ(format_memory_size(3072), "3.1k");
  EXPECT_EQ(format_memory_size(2359296), "2,359.3k");
  EXPECT_EQ(format_memory_size(524288), "524.3k");
  EXPECT_EQ(format_memory_size(512), "512");
}

TEST(EvalReport, RenderReportWritesJsonMarkdownAndFivePngs) {
  const auto dir = temp_dir("render");
  auto r = make_results();
  r.chimera_version.clear();
  r.created_utc.clear();
  const auto md_path = render_report(r, dir.string());
  EXPECT_EQ(fs::path(md_path), dir / "report.md");
  ASSERT_TRUE(is_plain_file(dir / "results.json"));
  const auto back = read_results_json((dir / "results.json").string());
  EXPECT_EQ(back.chimera_version, CHIMERA_VERSION);
  EXPECT_FALSE(back.created_utc.empty());
  EXPECT_TRUE(back.models == r.models);
  EXPECT_NE(read_text(md_path).find("| Chimera (ours) | no | 61.4k | 36.0 |"), std::string::npos);
  // Two of the three models have a matrix: figure 3 is 420 px per panel + 180.
  const std::pair<uint32_t, uint32_t> line{1000, 600}, matrix{420 * 2 + 180, 520};
  for (const auto& f : figure_specs()) {
    const auto png = dir / "figures" / f.file;
    ASSERT_TRUE(is_plain_file(png)) << png;
    EXPECT_GT(size_of(png), 1000) << png;
    EXPECT_EQ(png_size(png), std::string(f.file).rfind("fig3", 0) == 0 ? matrix : line) << png;
  }
  EXPECT_FALSE(path_exists(dir / "figures" / "plot_report.log"));
  remove_tree(dir);
}

// Restores an environment variable when the test ends.
struct EnvGuard {
  std::string name, old;
  bool had;
  EnvGuard(const char* n, const std::string& value) : name(n) {
    const char* v = std::getenv(n);
    had = v != nullptr;
    if (had) old = v;
    ::setenv(n, value.c_str(), 1);
  }
  ~EnvGuard() { had ? ::setenv(name.c_str(), old.c_str(), 1) : ::unsetenv(name.c_str()); }
};

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  return "";
}

TEST(EvalReport, MissingPlotToolsAreNamed) {
  const auto dir = temp_dir("missing");
  write_results_json(make_results(), (dir / "results.json").string());
  const auto json = (dir / "results.json").string();
  {
    EnvGuard script("CHIMERA_PLOT_SCRIPT", (dir / "nope.py").string());
    EXPECT_NE(error_of([&] { render_figures(json, (dir / "f").string()); }).find("nope.py: plot script not found"),
              std::string::npos);
  }
  {
    // The interpreter (CHIMERA_PYTHON, default: the one CMake found) does not exist.
    EnvGuard python("CHIMERA_PYTHON", (dir / "no_such_bin" / "python3").string());
    EXPECT_NE(error_of([&] { render_figures(json, (dir / "f").string()); }).find("python3"), std::string::npos);
  }
  {
    // A python3 whose matplotlib import fails: the script's exit code 3.
    const auto fake = dir / "fake_bin";
    make_dir(fake);
    std::ofstream(fake / "python3") << "#!/bin/sh\necho 'No module named matplotlib' >&2\nexit 3\n";
    ::chmod((fake / "python3").c_str(), 0755);
    EnvGuard python("CHIMERA_PYTHON", (fake / "python3").string());
    const auto msg = error_of([&] { render_figures(json, (dir / "f").string()); });
    EXPECT_NE(msg.find("matplotlib is missing"), std::string::npos) << msg;
  }
  remove_tree(dir);
}

PoseErrors errors_of(std::vector<double> t, std::vector<double> r) {
  return {torch::tensor(t, torch::kFloat64), torch::tensor(r, torch::kFloat64)};
}

TEST(EvalReport, BinsAreHalfOpenOnTheLeft) {
  const std::vector<int64_t> edges{0, 40, 80};
  EXPECT_EQ(bin_index(edges, 0), -1);
  EXPECT_EQ(bin_index(edges, 1), 0);
  EXPECT_EQ(bin_index(edges, 40), 0);
  EXPECT_EQ(bin_index(edges, 41), 1);
  EXPECT_EQ(bin_index(edges, 80), 1);
  EXPECT_EQ(bin_index(edges, 81), -1);

  auto b = BinnedAccuracy::with_edges(edges);
  // steps 10 (ok all), 40 (2m only), 50 (none), 90 (outside).
  const auto ignored = b.add(torch::tensor({10, 40, 50, 90}), errors_of({0.5, 1.5, 3.0, 0.1}, {5, 5, 5, 5}));
  EXPECT_EQ(ignored, 1);
  EXPECT_TRUE(same_counts(b.bins[0], counts(1, 1, 2, 2)));
  EXPECT_TRUE(same_counts(b.bins[1], counts(0, 0, 0, 1)));
  EXPECT_THROW(BinnedAccuracy::with_edges({0, 0}), std::invalid_argument);

  auto m = AccuracyMatrix::with_steps({40, 80}, edges);
  EXPECT_EQ(m.add(1, torch::tensor({30, 70}), errors_of({0.5, 0.5}, {50, 5})), 0);
  EXPECT_TRUE(same_counts(m.at(1, 0), counts(0, 1, 1, 1)));
  EXPECT_TRUE(same_counts(m.at(1, 1), counts(1, 1, 1, 1)));
  EXPECT_EQ(m.at(0, 0).total, 0);
}

TEST(EvalReport, MemoryStabilityMatchesHandComputedValues) {
  // Two tokens of one value: M_0 = (0, 0), M_1 = (1, 1), M_2 = (1, 3).
  // eta = (|M_1| + |M_2|) / 2 = (2 + 4) / 2 = 3; N_1 = 2/3, N_2 = 2/3.
  // Token change: token 0 = 1, token 1 = 1 + 2 = 3 -> shares 0.25, 0.75.
  MemoryStabilityAccumulator acc({0.0, 0.5, 1.0});
  acc.add_episode(torch::tensor({0.0, 0.0, 1.0, 1.0, 1.0, 3.0}).view({3, 2, 1}));
  auto s = acc.result();
  EXPECT_EQ(s.steps, (std::vector<int64_t>{1, 2}));
  ASSERT_EQ(s.normalized_update_norm.size(), 2u);
  EXPECT_NEAR(s.normalized_update_norm[0], 2.0 / 3.0, 1e-12);
  EXPECT_NEAR(s.normalized_update_norm[1], 2.0 / 3.0, 1e-12);
  EXPECT_EQ(s.token_change_counts, (std::vector<int64_t>{1, 1}));
  EXPECT_EQ(s.tokens, 2);

  // A teacher trajectory starts at B~_1 (first_step = 1): B~_1 = (2, 0), B~_2 = (2, 2).
  // eta = (2 + 4) / 2 = 3, N_2 = 2 / 3; averaged with the first episode's N_2 = 2/3.
  acc.add_episode(torch::tensor({2.0, 0.0, 2.0, 2.0}).view({2, 2, 1}), /*first_step=*/1);
  s = acc.result();
  EXPECT_EQ(s.episodes, 2);
  EXPECT_NEAR(s.normalized_update_norm[1], 2.0 / 3.0, 1e-12);
  EXPECT_NEAR(s.normalized_update_norm[0], 2.0 / 3.0, 1e-12);  // step 1 from episode 1 only
  // Episode 2 puts all change in token 1 (share 1.0 -> the last bin takes it).
  EXPECT_EQ(s.token_change_counts, (std::vector<int64_t>{2, 2}));
  EXPECT_EQ(s.token_change_episodes, 2);
}

TEST(EvalReport, SampledTeacherStabilityMatchesHandComputedValues) {
  // One token of two values, bottlenecks of the prefixes 1, 2, 3: B~_1 = (1, 0),
  // B~_2 = (1, 2), B~_3 = (4, 2); N sampled at steps 2 and 3 (before = B~_1, B~_2).
  // eta over the distinct prefixes 1, 2, 3 = (1 + 3 + 6) / 3 = 10/3;
  // N_2 = |B~_2 - B~_1| / eta = 2 * 3/10 = 0.6, N_3 = 3 * 3/10 = 0.9.
  MemoryStabilityAccumulator acc;
  const auto at = torch::tensor({1.0, 2.0, 4.0, 2.0}).view({2, 1, 2});
  const auto before = torch::tensor({1.0, 0.0, 1.0, 2.0}).view({2, 1, 2});
  acc.add_sampled_episode({2, 3}, at, before);
  auto s = acc.result();
  EXPECT_EQ(s.sampling, "prefixes");
  EXPECT_EQ(s.steps, (std::vector<int64_t>{2, 3}));
  ASSERT_EQ(s.normalized_update_norm.size(), 2u);
  EXPECT_NEAR(s.normalized_update_norm[0], 0.6, 1e-12);
  EXPECT_NEAR(s.normalized_update_norm[1], 0.9, 1e-12);
  EXPECT_EQ(s.episodes, 1);
  EXPECT_EQ(s.tokens, 1);
  EXPECT_TRUE(s.token_change_counts.empty() && s.token_change_edges.empty());
  // Steps without a predecessor, or not increasing, are refused.
  EXPECT_THROW(acc.add_sampled_episode({1, 3}, at, before), c10::Error);
  EXPECT_THROW(acc.add_sampled_episode({3, 2}, at, before), c10::Error);
}

TEST(EvalReport, MemoryStabilityIsIndependentOfTheOrderEpisodesArriveIn) {
  // What makes 1-rank and n-rank eval agree bit for bit: records are summed in
  // their order key, not in arrival order (floating-point sums depend on order).
  torch::manual_seed(7);
  std::vector<torch::Tensor> episodes;
  for (int i = 0; i < 5; ++i) episodes.push_back(torch::randn({9, 3, 4}, torch::kFloat64) * (i + 1));
  MemoryStabilityAccumulator in_order, shuffled;
  for (int i = 0; i < 5; ++i) in_order.add_episode(episodes[i], 0, true, i);
  for (int i : {3, 0, 4, 1, 2}) shuffled.add_episode(episodes[i], 0, true, i);
  EXPECT_TRUE(in_order.result() == shuffled.result());
  EXPECT_EQ(in_order.result().episodes, 5);
  EXPECT_EQ(in_order.result().token_change_episodes, 5);
}

// Row i of the predictions file the Python test checks (expected_row() in
// tests/python/test_eval_report.py): value k of pred12 = 0.5 i + 0.25 k, of the
// ground truth (t, R row-major) = 0.125 i - 0.5 k.
double prediction_value(int64_t i, int64_t k) { return 0.5 * i + 0.25 * k; }
double truth_value(int64_t i, int64_t k) { return 0.125 * i - 0.5 * k; }

PredictionBatch rows(int64_t first, int64_t n) {
  PredictionBatch b;
  const auto i = torch::arange(first, first + n, torch::kInt64);
  const auto k = torch::arange(12, torch::kFloat64);
  const auto fi = i.to(torch::kFloat64).unsqueeze(1);
  b.episode = i.div(4, "floor");
  b.seq_len = (torch::remainder(i, 2) + 1) * 100;
  b.memory_step = (torch::remainder(i, 5) + 1) * 10;
  b.query_step = (torch::remainder(i, 7) + 1).to(torch::kInt32);  // any integer dtype is accepted
  b.pred12 = fi * 0.5 + k * 0.25;
  const auto truth = fi * 0.125 - k * 0.5;
  b.true_t = truth.slice(1, 0, 3);
  b.true_R = truth.slice(1, 3, 12).reshape({n, 3, 3});
  b.errors = {i.to(torch::kFloat64) * 0.01, i.to(torch::kFloat32) * 1.5};
  return b;
}

void check_predictions(const std::string& path) {
  const auto t = read_predictions(path);
  ASSERT_EQ(t.rows(), 37u);
  EXPECT_EQ(t.model_names, (std::vector<std::string>{"Chimera", "Kinaema baseline"}));
  for (int64_t i = 0; i < 37; ++i) {
    EXPECT_EQ(t.model[i], i < 20 ? 0 : 1);
    EXPECT_EQ(t.episode[i], i / 4);
    EXPECT_EQ(t.seq_len[i], 100 * (i % 2 + 1));
    EXPECT_EQ(t.memory_step[i], 10 * (i % 5 + 1));
    EXPECT_EQ(t.query_step[i], i % 7 + 1);
    for (int64_t k = 0; k < 3; ++k) {
      EXPECT_FLOAT_EQ(t.pred_translation[i * 3 + k], prediction_value(i, k));
      EXPECT_FLOAT_EQ(t.true_translation[i * 3 + k], truth_value(i, k));
    }
    for (int64_t k = 0; k < 9; ++k) {
      EXPECT_FLOAT_EQ(t.pred_rotation[i * 9 + k], prediction_value(i, 3 + k));
      EXPECT_FLOAT_EQ(t.true_rotation[i * 9 + k], truth_value(i, 3 + k));
    }
    EXPECT_FLOAT_EQ(t.translation_error_m[i], 0.01f * i);
    EXPECT_FLOAT_EQ(t.rotation_error_deg[i], 1.5f * i);
  }
  // Independently of our reader: the raw C API sees chunked (37, 9) rotations.
  const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  ASSERT_GE(file, 0);
  const hid_t ds = H5Dopen2(file, "pred_rotation", H5P_DEFAULT);
  const hid_t space = H5Dget_space(ds);
  hsize_t dims[2] = {0, 0}, maxdims[2] = {0, 0};
  EXPECT_EQ(H5Sget_simple_extent_dims(space, dims, maxdims), 2);
  EXPECT_EQ(dims[0], 37u);
  EXPECT_EQ(dims[1], 9u);
  EXPECT_EQ(maxdims[0], H5S_UNLIMITED);
  const hid_t plist = H5Dget_create_plist(ds);
  EXPECT_EQ(H5Pget_layout(plist), H5D_CHUNKED);
  H5Pclose(plist);
  H5Sclose(space);
  H5Dclose(ds);
  H5Fclose(file);
}

// Also run by tests/python/test_eval_report.py with CHIMERA_PREDICTIONS_OUT set, to
// read the file with h5py; keep the rows in sync with its expected_row().
TEST(EvalReport, PredictionsFileForPython) {
  const char* out = std::getenv("CHIMERA_PREDICTIONS_OUT");
  const auto dir = temp_dir("predictions");
  const std::string path = out && *out ? std::string(out) : (dir / "predictions.h5").string();
  {
    PredictionsWriter w(path, {"Chimera", "Kinaema baseline"}, /*chunk_rows=*/8);  // small chunks: several per dataset
    w.append(0, rows(0, 20));
    w.append(1, rows(20, 10));
    w.append(1, rows(30, 0 + 7));
    EXPECT_EQ(w.rows(), 37);
    EXPECT_THROW(w.append(2, rows(0, 1)), std::invalid_argument);
    w.close();
  }
  check_predictions(path);
  remove_tree(dir);
}

// An error that unwinds past an open writer leaves neither an incomplete predictions.h5 nor its temp file.
TEST(EvalReport, AnUnclosedPredictionsWriterLeavesNoFile) {
  const auto dir = temp_dir("predictions_unclosed");
  const std::string path = (dir / "predictions.h5").string();
  {
    PredictionsWriter w(path, {"m"}, /*chunk_rows=*/8);
    w.append(0, rows(0, 5));
    EXPECT_TRUE(std::filesystem::exists(path + ".tmp"));
    EXPECT_FALSE(std::filesystem::exists(path)) << "a file at the final name must be complete";
  }
  EXPECT_FALSE(std::filesystem::exists(path));
  EXPECT_FALSE(std::filesystem::exists(path + ".tmp"));
  remove_tree(dir);
}

TEST(EvalReport, PredictionsErrorsNameTheFile) {
  const auto dir = temp_dir("predictions_bad");
  const auto path = (dir / "nope" / "predictions.h5").string();
  const auto msg = error_of([&] { PredictionsWriter w(path, {"m"}); });
  EXPECT_NE(msg.find(path), std::string::npos) << msg;
  EXPECT_NE(error_of([&] { read_predictions(path); }).find(path), std::string::npos);
  remove_tree(dir);
}

}  // namespace
}  // namespace chimera::trainer
