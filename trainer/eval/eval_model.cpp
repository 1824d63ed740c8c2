#include "trainer/eval/eval_model.h"

#include <torch/torch.h>

#include <algorithm>

#include "checkpoints/checkpoint.h"
#include "checkpoints/checkpoint_store.h"
#include "common/sha256.h"
#include "data/episode_dataset.h"
#include "data/episode_file.h"
#include "data/image_norm.h"
#include "trainer/model_factory.h"
#include "trainer/teacher_targets.h"

namespace chimera::trainer {
namespace {

// Kind, display name and memory size of a teacher / student trained with `config`.
void describe_teacher(LoadedModel& model, const config::Config& config, int64_t longest) {
  if (config.model.teacher.bottleneck) {
    model.result.kind = ModelKind::kTeacher;
    model.result.name = "LBHT (teacher)";
    model.result.memory_values = config.model.teacher.tokens * config.model.teacher.dim;
  } else {
    model.result.kind = ModelKind::kHistory;
    model.result.name = "History Transformer";
    model.result.memory_values = longest * config.model.teacher.dim;
  }
}

void describe_student(LoadedModel& model, const config::Config& config, const torch::Device& device, bool bf16) {
  // Other memory kinds (GRU, LRU, ...) sort with the undistilled baselines.
  const bool distilled = config.distill.weight > 0 && student_distillable(config);
  model.result.kind = distilled ? ModelKind::kChimera : ModelKind::kKinaema;
  model.result.name = student_display_name(config);
  model.rollout = std::make_shared<models::StudentRollout>(model.student, device, bf16);
  model.result.memory_values = model.student->memory_values();
}

}  // namespace

void LoadedModel::refresh() {
  if (rollout) rollout->refresh_weights();
}

LoadedModel load_model(const std::string& path, const torch::Device& device, bool bf16, int64_t longest) {
  const auto dir = checkpoints::CheckpointStore::resolve(path);
  const auto checkpoint = checkpoints::Checkpoint::open(dir);
  const auto stored = config::parse_config(checkpoint.config(), dir.string() + "/manifest.yaml config");
  LoadedModel model;
  model.result.checkpoint_path = dir.string();
  model.result.checkpoint_sha256 = common::Sha256::of_file(dir / "manifest.yaml");
  const auto names = checkpoint.module_names();
  if (std::find(names.begin(), names.end(), "teacher") != names.end()) {
    model.teacher = make_teacher(stored, false);
    checkpoint.load_module("teacher", *model.teacher);
    model.teacher->to(device);
    model.teacher->eval();
    describe_teacher(model, stored, longest);
  } else if (std::find(names.begin(), names.end(), "student") != names.end()) {
    model.student = make_student(stored, false);
    checkpoint.load_module("student", *model.student);
    model.student->to(device);
    model.student->eval();
    describe_student(model, stored, device, bf16);
  } else {
    throw std::invalid_argument(dir.string() + ": holds neither a teacher nor a student");
  }
  return model;
}

LoadedModel live_teacher(models::TeacherModel teacher, const config::Config& config, int64_t longest) {
  LoadedModel model;
  model.teacher = std::move(teacher);
  describe_teacher(model, config, longest);
  return model;
}

LoadedModel live_student(models::StudentModel student, const config::Config& config, const torch::Device& device,
                         bool bf16) {
  LoadedModel model;
  model.student = std::move(student);
  describe_student(model, config, device, bf16);
  return model;
}

std::vector<int64_t> episodes_at_least(data::EpisodeDataset& dataset, const std::string& split, int64_t length,
                                       int64_t limit) {
  std::vector<int64_t> episodes;
  for (int64_t e = 0; e < dataset.num_episodes() && (limit <= 0 || static_cast<int64_t>(episodes.size()) < limit); ++e)
    if (dataset.episode_length(e) >= length) episodes.push_back(e);
  if (episodes.empty()) {
    throw std::runtime_error(split + " (" +
                             (dataset.files().empty() ? std::string("no file") : dataset.files().front()) +
                             "): no episode has " + std::to_string(length) +
                             " steps (make the split with data.episode_length >= " + std::to_string(length) + ")");
  }
  return episodes;
}

bool rollout_in_bf16(const config::Config& config, const torch::Device& device) {
  // The bf16 inference copy is GPU only, so an explicit bf16 on CPU is an error rather than a
  // silent fp32 run.
  const std::string& precision = config.eval.precision;
  if (precision == "fp32") return false;
  if (precision == "bf16" && !device.is_cuda()) {
    throw std::invalid_argument(
        "eval.precision=bf16: the bf16 student rollout runs on a GPU only, and this eval "
        "runs on the CPU; use eval.precision=auto or fp32");
  }
  return precision == "bf16" || (config.train.bf16 && device.is_cuda());
}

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

EpisodeQueries::EpisodeQueries(data::EpisodeFile& file, int64_t local, int64_t length, bool observed)
    : file_(file), local_(local), observed_(observed) {
  poses_ = file.read_poses(local).narrow(0, 0, length).to(torch::kFloat64);
  if (observed) {
    query_steps_ = torch::arange(1, length + 1, torch::kInt64);
    query_poses_ = poses_;
  } else {
    query_steps_ = file.read_alt_first_seen(local).to(torch::kInt64) + 1;
    query_poses_ = file.read_alt_poses(local).to(torch::kFloat64);
  }
}

StepQueries EpisodeQueries::at(int64_t m, const torch::Device& device) const {
  StepQueries out;
  auto eligible = torch::nonzero(query_steps_.le(m)).flatten();
  if (observed_ && eligible.numel() > kMaxObservedQueries) {
    eligible = eligible.index_select(
        0, torch::linspace(0, eligible.numel() - 1, kMaxObservedQueries).round().to(torch::kInt64));
  }
  if (eligible.numel() == 0) return out;
  out.indices.assign(eligible.data_ptr<int64_t>(), eligible.data_ptr<int64_t>() + eligible.numel());
  const auto rgb = observed_ ? file_.read_rgb_at(local_, out.indices) : file_.read_alt_rgb_at(local_, out.indices);
  out.goals = data::normalize_on_device(rgb, device);
  out.truth = models::relative_pose(poses_[m - 1].unsqueeze(0), query_poses_.index_select(0, eligible));
  out.steps = query_steps_.index_select(0, eligible);
  return out;
}

}  // namespace chimera::trainer
