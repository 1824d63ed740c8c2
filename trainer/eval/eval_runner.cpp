#include "trainer/eval/eval_runner.h"

#include <torch/torch.h>

#include <algorithm>
#include <iostream>

#include "checkpoints/checkpoint.h"
#include "checkpoints/checkpoint_store.h"
#include "checkpoints/sha256.h"
#include "data/episode_dataset.h"
#include "data/image_norm.h"
#include "launch/rank_zero.h"
#include "launch/world.h"
#include "models/pose.h"
#include "models/student_step_graph.h"
#include "monitoring/monitor.h"
#include "trainer/eval/eval_metrics.h"
#include "trainer/eval/memory_stability.h"
#include "trainer/eval/model_names.h"
#include "trainer/eval/predictions_h5.h"
#include "trainer/eval/report.h"
#include "trainer/grad_reducer.h"
#include "trainer/model_factory.h"
#include "trainer/run_setup.h"
#include "trainer/teacher_targets.h"
#include "trainer/training_session.h"

namespace chimera::trainer {
namespace {

constexpr int64_t kGridPoints = 8;          // memory steps per sequence for curves and matrix rows
constexpr int64_t kMaxObservedQueries = 64;  // eval.queries=observed subsamples to this many

// One loaded checkpoint, ready to produce memories and decode queries.
struct LoadedModel {
  ModelResult result;  // name, kind, path, sha, memory size
  models::TeacherModel teacher{nullptr};
  models::StudentModel student{nullptr};
  // The student's recurrent rollout: one CUDA graph per step on GPU (launch-free replay),
  // the same eager update elsewhere. With bf16 (eval.precision, see rollout_in_bf16) the rollout
  // runs on a bf16 copy of the weights (models/inference_copy.h) and returns fp32 memories; the
  // rest of eval (frame encoding, decoding) stays fp32.
  std::shared_ptr<models::StudentRollout> rollout;
};

// longest: the longest evaluated length (the History Transformer's memory is that many frame tokens).
LoadedModel load_model(const std::string& path, const torch::Device& device, bool bf16, int64_t longest) {
  const auto dir = checkpoints::CheckpointStore::resolve(path);
  const auto checkpoint = checkpoints::Checkpoint::open(dir);
  const auto stored = config::parse_config(checkpoint.config(), dir.string() + "/manifest.yaml config");
  LoadedModel model;
  model.result.checkpoint_path = dir.string();
  model.result.checkpoint_sha256 = checkpoints::Sha256::of_file(dir / "manifest.yaml");
  const auto names = checkpoint.module_names();
  if (std::find(names.begin(), names.end(), "teacher") != names.end()) {
    model.teacher = make_teacher(stored, false);
    checkpoint.load_module("teacher", *model.teacher);
    model.teacher->to(device);
    model.teacher->eval();
    if (stored.model.teacher.bottleneck) {
      model.result.kind = ModelKind::kTeacher;
      model.result.name = "LBHT (teacher)";
      model.result.memory_values = stored.model.teacher.tokens * stored.model.teacher.dim;
    } else {
      model.result.kind = ModelKind::kHistory;
      model.result.name = "History Transformer";
      model.result.memory_values = longest * stored.model.teacher.dim;
    }
  } else if (std::find(names.begin(), names.end(), "student") != names.end()) {
    model.student = make_student(stored, false);
    checkpoint.load_module("student", *model.student);
    model.student->to(device);
    model.student->eval();
    // Other memory kinds (GRU, LRU, ...) sort with the undistilled baselines.
    const bool distilled = stored.distill.weight > 0 && student_distillable(stored);
    model.result.kind = distilled ? ModelKind::kChimera : ModelKind::kKinaema;
    model.result.name = student_display_name(stored);
    model.rollout = std::make_shared<models::StudentRollout>(model.student, device, bf16);
    model.result.memory_values = model.student->memory_values();
  } else {
    throw std::invalid_argument(dir.string() + ": holds neither a teacher nor a student");
  }
  return model;
}

// eval.precision resolved on this device: auto = train.bf16 on GPU. The bf16 inference copy is
// GPU only, so an explicit bf16 on CPU is an error rather than a silent fp32 run.
bool rollout_in_bf16(const config::Config& config, const torch::Device& device) {
  const std::string& precision = config.eval.precision;
  if (precision == "fp32") return false;
  if (precision == "bf16" && !device.is_cuda()) {
    throw std::invalid_argument("eval.precision=bf16: the bf16 student rollout runs on a GPU only, and this eval "
                                "runs on the CPU; use eval.precision=auto or fp32");
  }
  return precision == "bf16" || (config.train.bf16 && device.is_cuda());
}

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

// The memories of one episode at the grid steps: tokens (G, S, E); for the History
// Transformer the frame tokens of each prefix, (G, T, E) with valid (G, T) marking frames
// 1..m of row m (undefined otherwise). With `stability`, also what the stability analysis
// needs: the student's whole trajectory M_0..M_T (one rollout), or the teacher's bottleneck
// at m - 1 for every grid step m >= 2 (the teacher is non-causal: B~_{m-1} is its own prefix).
// The History Transformer has none (its memory grows with t).
struct EpisodeMemories {
  models::MemoryTokens at_grid;
  torch::Tensor trajectory;             // (T + 1, S, E) student only
  std::vector<int64_t> sampled_steps;   // teacher: grid steps m >= 2
  torch::Tensor sampled_at, sampled_before;  // teacher: (K, S, E) B~_m and B~_{m-1}
};

EpisodeMemories memories_of(LoadedModel& model, const torch::Tensor& images, const torch::Tensor& odometry,
                            const std::vector<int64_t>& grid, bool stability) {
  EpisodeMemories out;
  if (model.teacher) {
    const auto obs = model.teacher->encode_frames(images, odometry);  // (1, T, D)
    if (model.result.kind == ModelKind::kHistory) {
      // Non-causal: frame i of prefix m attends to frames 1..m only, so each grid step is its
      // own pass; one batch, row g padded to T and cut to grid[g] frames by `lengths`.
      const auto rows = static_cast<int64_t>(grid.size());
      const auto lengths = torch::tensor(grid, torch::kInt64).to(obs.device());
      out.at_grid = model.teacher->memory(obs.expand({rows, -1, -1}), lengths);
      return out;
    }
    if (!stability) {
      out.at_grid.tokens = bottleneck_at_ends(model.teacher, obs, grid).squeeze(1);
      return out;
    }
    // One batch of prefixes: the grid steps and their predecessors, increasing.
    std::vector<int64_t> ends(grid);
    for (int64_t m : grid)
      if (m >= 2) ends.push_back(m - 1);
    std::sort(ends.begin(), ends.end());
    ends.erase(std::unique(ends.begin(), ends.end()), ends.end());
    const auto all = bottleneck_at_ends(model.teacher, obs, ends).squeeze(1);  // (N, S, E)
    auto index_of = [&](int64_t step) {
      return static_cast<int64_t>(std::lower_bound(ends.begin(), ends.end(), step) - ends.begin());
    };
    std::vector<int64_t> grid_rows, at_rows, before_rows;
    for (int64_t m : grid) {
      grid_rows.push_back(index_of(m));
      if (m < 2) continue;
      out.sampled_steps.push_back(m);
      at_rows.push_back(index_of(m));
      before_rows.push_back(index_of(m - 1));
    }
    auto rows = [&](const std::vector<int64_t>& r) {
      return all.index_select(0, torch::tensor(r, torch::kInt64).to(all.device()));
    };
    out.at_grid.tokens = rows(grid_rows);
    if (!out.sampled_steps.empty()) {
      out.sampled_at = rows(at_rows);
      out.sampled_before = rows(before_rows);
    }
    return out;
  }
  const int64_t length = images.size(1);
  const auto obs = model.student->encode_frames(images, odometry);  // (1, T, D)
  TORCH_CHECK(obs.size(1) == length, "eval: ", obs.size(1), " observation tokens for ", length, " frames");
  const auto all = torch::cat(model.rollout->run(obs, model.student->init_memory(1)));  // (T + 1, S, E)
  out.at_grid.tokens = all.index_select(0, torch::tensor(grid, torch::kInt64).to(all.device()));
  if (stability) out.trajectory = all;
  return out;
}

// Decodes `goals` (Q, 3, H, W) from the memory at grid step g -> (Q, 12).
torch::Tensor decode(LoadedModel& model, const models::MemoryTokens& at_grid, int64_t g, const torch::Tensor& goals) {
  models::MemoryTokens one;
  one.tokens = at_grid.tokens.narrow(0, g, 1);  // (1, S, E)
  if (at_grid.valid.defined()) one.valid = at_grid.valid.narrow(0, g, 1);
  if (model.teacher) return model.teacher->decode(one, goals.unsqueeze(0)).squeeze(0);
  return model.student->decode(one.tokens, goals.unsqueeze(0)).squeeze(0);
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
      int64_t counted = 0;
      for (int64_t episode = 0; episode < dataset->num_episodes(); ++episode) {
        if (dataset->episode_length(episode) < length) continue;
        if (config.eval.episodes > 0 && counted >= config.eval.episodes) break;
        ++counted;
        if (counted % comm->size() != static_cast<int64_t>(comm->rank())) continue;  // this rank's share
        if (monitor) monitor->metrics().heartbeat();
        int64_t local = 0;
        auto& file = dataset->file_of(episode, local);
        const auto images = data::normalize_on_device(file.read_rgb(local, 0, length), device).unsqueeze(0);
        const auto odometry = file.read_odometry(local).narrow(0, 0, length).unsqueeze(0).to(device);
        const auto poses = file.read_poses(local).narrow(0, 0, length).to(torch::kFloat64);
        // Stability at the longest length only, so N_t and the histogram describe the same sequences.
        EpisodeMemories memories = memories_of(model, images, odometry, grid, is_longest);
        if (memories.trajectory.defined()) stability.add_episode(memories.trajectory, 0, true, episode);
        if (!memories.sampled_steps.empty()) {
          stability.add_sampled_episode(memories.sampled_steps, memories.sampled_at, memories.sampled_before, episode);
        }

        // Candidate queries and the step at which each became answerable (1-based).
        torch::Tensor query_images, query_poses, query_steps;
        if (observed) {
          query_steps = torch::arange(1, length + 1, torch::kInt64);
          query_poses = poses;
        } else {
          query_steps = file.read_alt_first_seen(local).to(torch::kInt64) + 1;
          query_poses = file.read_alt_poses(local).to(torch::kFloat64);
        }
        for (size_t g = 0; g < grid.size(); ++g) {
          const int64_t m = grid[g];
          auto eligible = torch::nonzero(query_steps.le(m)).flatten();
          if (observed && eligible.numel() > kMaxObservedQueries) {
            eligible = eligible.index_select(0, torch::linspace(0, eligible.numel() - 1, kMaxObservedQueries)
                                                    .round().to(torch::kInt64));
          }
          if (eligible.numel() == 0) continue;
          std::vector<int64_t> indices(eligible.data_ptr<int64_t>(), eligible.data_ptr<int64_t>() + eligible.numel());
          const auto rgb = observed ? file.read_rgb_at(local, indices) : file.read_alt_rgb_at(local, indices);
          const auto goals = data::normalize_on_device(rgb, device);
          const auto truth = models::relative_pose(poses[m - 1].unsqueeze(0), query_poses.index_select(0, eligible));
          auto pred = decode(model, memories.at_grid, static_cast<int64_t>(g), goals).to(torch::kFloat64).cpu();
          if (hooks.predictions) pred = hooks.predictions(pred, truth).to(torch::kFloat64).cpu();
          const PoseErrors errors = pose_errors(pred, truth.translation, truth.rotation);
          const auto steps = query_steps.index_select(0, eligible);
          if (m == length) entry.accuracy.add(errors);
          if (is_longest) {
            if (m == length) result.query_age.by_query_step.add(steps, errors);
            result.encoded_length.accuracy[g].add(errors);
            result.matrix.add(static_cast<int64_t>(g), steps, errors);
          }
          if (predictions) {
            PredictionBatch batch{torch::full({eligible.numel()}, episode, torch::kInt64),
                                  torch::full({eligible.numel()}, length, torch::kInt64),
                                  torch::full({eligible.numel()}, m, torch::kInt64), steps, pred,
                                  truth.translation, truth.rotation, errors};
            predictions->append(static_cast<int>(model_index), batch);
          }
        }
      }
      if (counted == 0) {
        throw std::runtime_error("eval: no episode of " + config.eval.split + " has " + std::to_string(length) +
                                 " steps (make the split with data.episode_length >= " + std::to_string(length) +
                                 ")");
      }
      evaluated = std::max(evaluated, counted);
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
    std::cout << "eval: wrote " << report << "\n";
  });
  return 0;
}

}  // namespace chimera::trainer
