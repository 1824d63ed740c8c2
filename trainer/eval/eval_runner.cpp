#include "trainer/eval/eval_runner.h"

#include <torch/torch.h>

#include <algorithm>
#include <cstdio>
#include <iostream>

#include "checkpoints/checkpoint.h"
#include "checkpoints/checkpoint_store.h"
#include "common/sha256.h"
#include "data/episode_dataset.h"
#include "data/image_norm.h"
#include "launch/rank_zero.h"
#include "launch/world.h"
#include "models/pose.h"
#include "models/student_step_graph.h"
#include "monitoring/monitor.h"
#include "trainer/eval/eval_metrics.h"
#include "trainer/eval/eval_model.h"
#include "trainer/eval/memory_stability.h"
#include "trainer/eval/model_names.h"
#include "trainer/eval/predictions_h5.h"
#include "trainer/eval/report.h"
#include "trainer/model_factory.h"
#include "trainer/run_setup.h"
#include "trainer/teacher_targets.h"
#include "trainer/runtime.h"

namespace chimera::trainer {
namespace {

constexpr int64_t kGridPoints = 8;          // memory steps per sequence for curves and matrix rows

std::vector<int64_t> memory_grid(int64_t length) {
  std::vector<int64_t> grid;
  for (int64_t i = 1; i <= kGridPoints; ++i) {
    const int64_t step = std::max<int64_t>(1, length * i / kGridPoints);
    if (grid.empty() || step > grid.back()) grid.push_back(step);
  }
  return grid;
}

std::vector<int64_t> query_edges(int64_t length) {
  std::vector<int64_t> edges = {0};
  for (int64_t step : memory_grid(length)) edges.push_back(step);
  return edges;
}

// Every AccuracyCounter of a result, in a fixed order (for summing over ranks).
std::vector<AccuracyCounter*> counters_of(ModelResult& result) {
  std::vector<AccuracyCounter*> all;
  for (auto& entry : result.table) all.push_back(&entry.accuracy);
  for (auto& bin : result.query_age.by_query_step.bins) all.push_back(&bin);
  for (auto& counter : result.encoded_length.accuracy) all.push_back(&counter);
  for (auto& cell : result.matrix.cells) all.push_back(&cell);
  return all;
}

void sum_over_ranks(ModelResult& result, launch::Communicator& comm) {
  if (comm.size() == 1) return;
  auto counters = counters_of(result);
  auto packed = torch::zeros({static_cast<int64_t>(counters.size()), 4}, torch::kInt64);
  auto access = packed.accessor<int64_t, 2>();
  for (size_t i = 0; i < counters.size(); ++i) {
    for (int k = 0; k < 3; ++k) access[i][k] = counters[i]->within[k];
    access[i][3] = counters[i]->total;
  }
  comm.all_reduce(packed, launch::ReduceOp::kSum, "eval-counts");
  for (size_t i = 0; i < counters.size(); ++i) {
    for (int k = 0; k < 3; ++k) counters[i]->within[k] = access[i][k];
    counters[i]->total = access[i][3];
  }
}

}  // namespace

EvalResults run_evaluation(const config::Config& config, const EvalHooks& hooks) {
  const torch::Device device = training_device(config.train);
  auto& world = launch::World::get();
  auto comm = world.new_communicator(communicator_options(config.distributed), torch::Device(torch::kCPU));
  if (config.eval.checkpoints.empty()) {
    throw std::invalid_argument("eval.checkpoints is empty: name the checkpoints to evaluate, "
                                "e.g. eval.checkpoints=[runs/teacher,runs/student]");
  }
  auto dataset = open_split(config, config.eval.split);
  const auto monitor = start_monitor(config, *comm, "eval");
  const bool observed = config.eval.queries == "observed";

  EvalResults results;
  results.settings.split = config.eval.split;
  results.settings.data_path = dataset->files().empty() ? "" : dataset->files().front();
  results.settings.seq_lens = config.eval.seq_lens;
  results.settings.query_kind = observed ? "observed" : "alternative";
  results.settings.world_size = comm->size();
  results.settings.device = device_name(device);
  const bool bf16 = rollout_in_bf16(config, device);
  results.settings.precision = bf16 ? "bf16" : "fp32";
  results.settings.seed = static_cast<uint64_t>(config.train.seed);
  results.settings.resolved_config = config::to_yaml(config);

  std::unique_ptr<PredictionsWriter> predictions;
  torch::NoGradGuard no_grad;
  const int64_t longest = *std::max_element(config.eval.seq_lens.begin(), config.eval.seq_lens.end());
  std::vector<LoadedModel> loaded;
  std::vector<std::string> names;
  for (const std::string& path : config.eval.checkpoints) {
    loaded.push_back(load_model(path, device, bf16, longest));
    names.push_back(loaded.back().result.name);
  }
  names = unique_display_names(names, config.eval.checkpoints);
  for (size_t i = 0; i < loaded.size(); ++i) loaded[i].result.name = names[i];
  if (config.eval.save_predictions) {
    // One file per rank (rank 0: predictions.h5), so ranks never share an HDF5 handle.
    const std::string name =
        comm->rank() == 0 ? "predictions.h5" : "predictions-rank" + std::to_string(comm->rank()) + ".h5";
    std::filesystem::create_directories(config.eval.out);
    predictions = std::make_unique<PredictionsWriter>((std::filesystem::path(config.eval.out) / name).string(), names);
    std::vector<std::string> shas;
    for (const auto& model : loaded) shas.push_back(model.result.checkpoint_sha256);
    predictions->set_provenance(CHIMERA_VERSION, shas);
  }
  for (size_t model_index = 0; model_index < loaded.size(); ++model_index) {
    LoadedModel& model = loaded[model_index];
    ModelResult& result = model.result;
    result.query_age.memory_step = longest;
    result.query_age.by_query_step = BinnedAccuracy::with_edges(query_edges(longest));
    result.encoded_length.steps = memory_grid(longest);
    result.encoded_length.accuracy.resize(result.encoded_length.steps.size());
    result.matrix = AccuracyMatrix::with_steps(memory_grid(longest), query_edges(longest));
    MemoryStabilityAccumulator stability;
    int64_t evaluated = 0;

    for (int64_t length : config.eval.seq_lens) {
      SeqLenAccuracy entry;
      entry.seq_len = length;
      const auto grid = memory_grid(length);
      const bool is_longest = length == longest;
      const std::vector<int64_t> episodes =
          episodes_at_least(*dataset, "eval.split=" + config.eval.split, length, config.eval.episodes);
      for (size_t i = comm->rank(); i < episodes.size(); i += comm->size()) {  // this rank's share
        const int64_t episode = episodes[i];
        if (monitor) monitor->metrics().heartbeat();
        int64_t local = 0;
        auto& file = dataset->file_of(episode, local);
        const auto images = data::normalize_on_device(file.read_rgb(local, 0, length), device).unsqueeze(0);
        const auto odometry = file.read_odometry(local).narrow(0, 0, length).unsqueeze(0).to(device);
        // Stability at the longest length only, so N_t and the histogram describe the same sequences.
        EpisodeMemories memories = memories_of(model, images, odometry, grid, is_longest);
        if (memories.trajectory.defined()) stability.add_episode(memories.trajectory, 0, true, episode);
        if (!memories.sampled_steps.empty()) {
          stability.add_sampled_episode(memories.sampled_steps, memories.sampled_at, memories.sampled_before, episode);
        }

        const EpisodeQueries candidates(file, local, length, observed);
        for (size_t g = 0; g < grid.size(); ++g) {
          const int64_t m = grid[g];
          const StepQueries q = candidates.at(m, device);
          if (q.empty()) continue;
          const auto& truth = q.truth;
          const auto& steps = q.steps;
          const auto n = static_cast<int64_t>(q.indices.size());
          auto pred = decode(model, memories.at_grid, static_cast<int64_t>(g), q.goals).to(torch::kFloat64).cpu();
          if (hooks.predictions) pred = hooks.predictions(pred, truth).to(torch::kFloat64).cpu();
          const PoseErrors errors = pose_errors(pred, truth.translation, truth.rotation);
          if (m == length) entry.accuracy.add(errors);
          if (is_longest) {
            if (m == length) result.query_age.by_query_step.add(steps, errors);
            result.encoded_length.accuracy[g].add(errors);
            result.matrix.add(static_cast<int64_t>(g), steps, errors);
          }
          if (predictions) {
            PredictionBatch batch{torch::full({n}, episode, torch::kInt64), torch::full({n}, length, torch::kInt64),
                                  torch::full({n}, m, torch::kInt64), steps, pred,
                                  truth.translation, truth.rotation, errors};
            predictions->append(static_cast<int>(model_index), batch);
          }
        }
      }
      evaluated = std::max(evaluated, static_cast<int64_t>(episodes.size()));
      result.table.push_back(entry);
    }
    sum_over_ranks(result, *comm);
    stability.merge_over(*comm);
    result.stability = stability.result();
    results.settings.episodes = evaluated;
    if (monitor) report_eval_accuracy(result, monitor->metrics());
    results.models.push_back(result);
  }
  if (predictions) predictions->close();
  if (monitor) monitor->end_run(monitoring::RunEnd::kComplete);
  return results;
}

int run_eval_command(const config::Config& config) {
  const EvalResults results = run_evaluation(config);
  launch::rank_zero_only([&] {
    const std::string report = render_report(results, config.eval.out);
    // Table 1 on the terminal as well (report.md has it beside the figures).
    for (const ModelResult& model : results.models) {
      for (const SeqLenAccuracy& entry : model.table) {
        const auto percent = entry.accuracy.percent();
        std::printf("eval: %-28s T %4lld  1m/10 %5.1f  1m/90 %5.1f  2m/90 %5.1f %%  (%lld queries)\n",
                    model.name.c_str(), static_cast<long long>(entry.seq_len), percent[0], percent[1], percent[2],
                    static_cast<long long>(entry.accuracy.total));
      }
    }
    std::cout << "eval: wrote " << report << "\n";
  });
  return 0;
}

}  // namespace chimera::trainer
