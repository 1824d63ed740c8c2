#include "trainer/distill_stage.h"

#include <torch/torch.h>

#include <algorithm>
#include <iostream>
#include <vector>

#include "data/image_norm.h"
#include "launch/world.h"
#include "models/losses.h"
#include "models/training_update_graph.h"
#include "models/train_flops.h"
#include "trainer/autocast.h"
#include "trainer/cache/cached_teacher_targets.h"
#include "trainer/eval/validation.h"
#include "trainer/grad_reducer.h"
#include "trainer/model_factory.h"
#include "trainer/run_setup.h"
#include "trainer/sampler_checkpoint.h"
#include "trainer/runtime.h"
#include "trainer/sample_rng.h"
#include "trainer/teacher_targets.h"
#include "trainer/training_session.h"

namespace chimera::trainer {
namespace {

// The steps (frame counts) after which the memory is detached: every `bptt`
// frames (0 = every segment) and always at the end.
std::vector<int64_t> detach_points(const std::vector<int64_t>& ends, int64_t bptt) {
  if (bptt <= 0) return ends;
  std::vector<int64_t> points;
  for (int64_t t = bptt; t < ends.back(); t += bptt) points.push_back(t);
  points.push_back(ends.back());
  return points;
}

// The factor on each segment end's local mean L_RPE (models::rpe_loss): `mean` makes it the
// mean over the global batch's valid queries; `sum` the paper's sum over each sample's queries,
// averaged over the batch as L_dist is (equal batches on every rank).
std::vector<double> rpe_segment_scales(const std::string& reduction, const data::Batch& batch,
                                       launch::Communicator& comm) {
  std::vector<torch::Tensor> valid;
  for (const auto& q : batch.queries) valid.push_back(q.valid);
  if (reduction == "mean") return global_mean_scales(valid, comm);
  std::vector<double> scales;
  for (const auto& v : valid) scales.push_back(v.sum().item<double>() / static_cast<double>(v.size(0)));
  return scales;
}

// How many leading queries of every sample of `q` are observed frames with their window index
// (the batch builder's layout: observed first, then alternative views and padding), when that
// count is the same for every sample; else 0. Host tensors: no device synchronisation.
int64_t leading_frame_queries(const data::QuerySet& q) {
  if (!q.frame_index.defined()) return 0;
  const auto is_frame = q.frame_index.ge(0).logical_and(q.valid);  // (B, Q)
  const int64_t n = is_frame[0].sum().item<int64_t>();
  const bool leading =
      n > 0 && is_frame.narrow(1, 0, n).all().item<bool>() && is_frame.sum().item<int64_t>() == n * is_frame.size(0);
  return leading ? n : 0;
}

// leading_frame_queries of each segment end, in order.
std::vector<int64_t> frame_queries_per_end(const data::Batch& batch) {
  std::vector<int64_t> counts;
  for (const auto& q : batch.queries) counts.push_back(leading_frame_queries(q));
  return counts;
}

// Whether one goal encoding of the window's frames pays off (more frame queries than frames) and
// can serve every piece (the rollout detached at the segment ends only).
bool frame_goals_pay_off(const std::vector<int64_t>& frame_queries, int64_t frames, int64_t bptt) {
  int64_t total = 0;
  for (int64_t n : frame_queries) total += n;
  return bptt <= 0 && total > frames;
}

// The goal tokens of one segment end's queries (B, Q, P, D): its `n_frames` leading observed
// frames gathered from `frame_goals` (B, T, P, D), the goal encoder run once over the window, the
// other queries encoded here. With n_frames 0 every query is encoded here.
torch::Tensor segment_goal_tokens(models::StudentModel& student, const data::QuerySet& q, int64_t n_frames,
                                  const torch::Tensor& frame_goals, const torch::Device& device) {
  if (n_frames == 0) return student->encode_goals(data::normalize_on_device(q.images, device, q.valid));
  const int64_t batch = frame_goals.size(0), p = frame_goals.size(2), d = frame_goals.size(3);
  const auto index = q.frame_index.narrow(1, 0, n_frames).to(device, true).view({batch, n_frames, 1, 1});
  auto tokens = frame_goals.gather(1, index.expand({batch, n_frames, p, d}));
  const int64_t rest = q.images.size(1) - n_frames;
  if (rest == 0) return tokens;
  const auto others = student->encode_goals(
      data::normalize_on_device(q.images.narrow(1, n_frames, rest), device, q.valid.narrow(1, n_frames, rest)));
  return torch::cat({tokens, others.to(tokens.dtype())}, 1);
}

// The progress lines' prefix: "chimera" | "kinaema" | the memory kind ("gru"; "gru-distilled" with λ > 0).
std::string progress_name(const config::Config& config) {
  const bool distilled = effective_distill_weight(config) > 0;
  const std::string& kind = config.model.student.kind;
  if (kind == "kinaema") return distilled ? "chimera" : "kinaema";
  return distilled ? kind + "-distilled" : kind;
}

}  // namespace

bool graph_rollout_enabled(const config::Config& config, const torch::Device& device) {
  const std::string& mode = config.train.graph_rollout;
  return mode == "on" || (mode == "auto" && device.is_cuda());
}

std::shared_ptr<models::TrainingRollout> make_training_rollout(const config::Config& config,
                                                               const models::StudentModel& student,
                                                               const torch::Device& device) {
  if (!graph_rollout_enabled(config, device)) return nullptr;
  return std::make_shared<models::TrainingRollout>(student, device, config.train.bf16);
}

bool shares_frame_goal_encoding(const data::Batch& batch, int64_t bptt) {
  return frame_goals_pay_off(frame_queries_per_end(batch), batch.length, bptt);
}

StepOutput distill_step(DistillStepContext& ctx, const data::Batch& batch, const torch::Tensor& targets) {
  const config::Config& config = *ctx.config;
  const std::vector<int64_t>& ends = batch.segment_ends;
  const torch::Device device = ctx.device;
  auto& student = ctx.student;
  const bool distill = targets.defined();
  const auto images = data::normalize_on_device(batch.rgb, device);  // (B, T, 3, S, S)
  const auto odometry = batch.odometry.to(device, true);
  const int64_t batch_size = images.size(0);

  // Loss sums stay on the device: no host synchronisation inside the rollout (read at log time).
  const auto sum_opts = torch::TensorOptions().dtype(torch::kFloat32).device(device);
  torch::Tensor rpe_sum = torch::zeros({}, sum_opts), dist_sum = torch::zeros({}, sum_opts);
  torch::Tensor memory = student->init_memory(batch_size);
  torch::Tensor pending;  // loss of the piece of rollout since the last detach
  size_t next_end = 0;
  int64_t piece_start = 0;
  const auto points = detach_points(ends, config.distill.bptt);
  // Before the rollout: no collective inside it.
  const auto rpe_scales = rpe_segment_scales(config.distill.rpe_reduction, batch, *ctx.comm);
  // Shared goal encoding of the window's frames: each piece but the last reads a detached copy
  // (float32, so that the pieces' gradients add up unrounded), the last reads the encoding itself,
  // so that its one backward (the one that all-reduces) also carries the earlier pieces' gradient
  // through the goal encoder.
  auto frame_queries = frame_queries_per_end(batch);
  const bool share_frame_goals = frame_goals_pay_off(frame_queries, batch.length, config.distill.bptt);
  if (!share_frame_goals) std::fill(frame_queries.begin(), frame_queries.end(), 0);
  torch::Tensor frame_goals, frame_goals_copy;  // (B, T, P, D)
  for (size_t p = 0; p < points.size(); ++p) {
    const int64_t piece_end = points[p];
    AutocastGuard autocast(device, config.train.bf16);
    // The memory-independent part of every update of the piece at once (Kinaema: the õ half of
    // its correction layer, one matmul instead of one per step, forward and backward).
    const auto obs =
        student->prepare_observations(student->encode_frames(images.narrow(1, piece_start, piece_end - piece_start),
                                                             odometry.narrow(1, piece_start, piece_end - piece_start)));
    const bool last = p + 1 == points.size();
    if (share_frame_goals && !frame_goals.defined()) {
      frame_goals = student->encode_goals(images);
      frame_goals_copy = frame_goals.detach().to(torch::kFloat32).requires_grad_();
    }
    const torch::Tensor& piece_goals = last ? frame_goals : frame_goals_copy;
    for (int64_t t = piece_start; t < piece_end; ++t) {
      // One recompute node per update (graphed, or train.activation_checkpointing=full): the piece
      // keeps only M_t per step for its backward (models/training_update_graph.h, student_model.cpp).
      const auto prepared = obs.select(1, t - piece_start);
      memory = ctx.rollout ? ctx.rollout->update(memory, prepared) : student->update_prepared(memory, prepared);
      if (next_end < ends.size() && t + 1 == ends[next_end]) {
        const data::QuerySet& q = batch.queries[next_end];
        // Packed on the device from the loader's pinned tensors (a host-made tensor would be pageable).
        const auto target = models::pack_pose12(q.translation.to(device, true), q.rotation.to(device, true));
        const auto pose =
            student
                ->decode_tokens(memory, segment_goal_tokens(student, q, frame_queries[next_end], piece_goals, device))
                .to(torch::kFloat32);
        const auto rpe = rpe_scales[next_end] * models::rpe_loss(pose, target, q.valid.to(device, true));
        auto loss = rpe;
        rpe_sum = rpe_sum + rpe.detach();
        if (distill) {
          const auto dist =
              models::distillation_loss(student->distill_memory(memory).to(torch::kFloat32), targets[next_end]);
          loss = loss + ctx.weight * dist;
          dist_sum = dist_sum + dist.detach();
        }
        pending = pending.defined() ? pending + loss : loss;
        ++next_end;
      }
    }
    if (pending.defined()) {
      // Only the last backward of the step all-reduces (the others accumulate).
      std::optional<GradReducer::NoSyncGuard> no_sync;
      if (!last && ctx.reducer) no_sync.emplace(*ctx.reducer);
      if (last && frame_goals_copy.defined() && frame_goals_copy.grad().defined())
        torch::autograd::backward(
            {pending, frame_goals},
            {torch::ones_like(pending), frame_goals_copy.grad().to(frame_goals.dtype(), false, /*copy=*/true)});
      else
        pending.backward();
      pending = torch::Tensor();
    }
    memory = memory.detach();
    piece_start = piece_end;
  }

  StepOutput out;
  out.loss = (rpe_sum + ctx.weight * dist_sum).detach();
  out.components = {{"rpe", rpe_sum}};
  if (distill) {
    out.components["dist"] = dist_sum;
    out.components["λ·dist"] = ctx.weight * dist_sum;  // the share of the loss: loss = rpe + λ·dist
  }
  out.sequences = batch_size;
  out.frames = batch_size * batch.length;
  int64_t queries = 0;  // every end's query slots (at the paper's density each end asks its own number)
  for (const auto& q : batch.queries) queries += q.images.size(1);
  out.flops = static_cast<double>(batch_size) *
              models::student_train_flops(student->options, batch.length, static_cast<int64_t>(ends.size()), queries);
  return out;
}

int run_distillation(const config::Config& config, const StageOptions& options) {
  const std::filesystem::path run_dir = config.distill.out;
  const double weight = effective_distill_weight(config);  // 0 for memories without a teacher-shaped slot bank
  auto dataset = open_split(config, "train");
  torch::manual_seed(static_cast<uint64_t>(config.train.seed));  // same initial weights on every run
  auto student = make_student(config);
  const torch::Device device = training_device(config.train);
  student->to(device);

  std::unique_ptr<TeacherTargets> teacher;
  cache::CachedTeacherTargets* cached = nullptr;
  if (weight > 0) {
    if (config.distill.teacher == "cache") {
      auto source = std::make_unique<cache::CachedTeacherTargets>(config, *dataset, launch::World::get().is_rank0());
      cached = source.get();
      teacher = std::move(source);
    } else {
      teacher = std::make_unique<LiveTeacherTargets>(config.distill.teacher_checkpoint, device, config.train.bf16);
    }
  }

  // The log name tells Chimera and Kinaema runs side by side apart; loss = rpe + λ·dist (the raw
  // L_dist is in the metrics).
  const SessionSetup setup{"distill", run_dir, dataset->num_episodes(), config.distill.epochs, config.train.steps,
                           progress_name(config), {"rpe", "λ·dist"}};
  TrainingSession session(config, setup, *student, "student");
  if (cached) cached->set_metrics(session.metrics());
  session.set_validation(make_validation(config, live_student(student, config, device, rollout_in_bf16(config, device)),
                                         config.distill.max_len, device, session.communicator()));
  // Resume (or its refusal) before the run folder gets this run's config.yaml.
  const data::SamplerState start = resume_with_sampler(session);
  prepare_run_dir(config, run_dir, options.print_config);
  data::BatchOptions batch_options;
  batch_options.min_len = config.distill.min_len;
  batch_options.max_len = config.distill.max_len;
  batch_options.segments = config.distill.segments;
  batch_options.stride = config.cache.stride;  // the plan the cache was built for (data/segment_plan.h)
  batch_options.observed_queries = config.distill.queries > 0 ? config.distill.queries / 2 : -1;
  batch_options.alt_queries = config.distill.queries > 0 ? config.distill.queries - config.distill.queries / 2 : -1;
  batch_options.random_window = false;  // prefixes from the episode start, as the teacher (and its cache) sees them
  data::BatchLoader loader(dataset,
                           sampler_options(config, dataset->num_episodes(), session.rank(), session.world_size()),
                           batch_options, loader_options(config), start);

  // One batch of look-ahead, so the cache reads the next batch's targets while
  // this step runs. `ahead_state` is where that batch sits in the sampler: it is
  // what a checkpoint stores (the next batch to train on), exactly as without look-ahead.
  DistillStepContext ctx{student,
                         &config,
                         device,
                         weight,
                         &session.reducer(),
                         &session.communicator(),
                         make_training_rollout(config, student, device)};
  std::optional<data::Batch> ahead;
  data::SamplerState ahead_state = loader.state();
  double ahead_wait = 0;
  auto fetch_ahead = [&] {
    ahead_state = loader.state();
    ahead = loader.next();
    ahead_wait = loader.last_data_wait_seconds();
    if (teacher) teacher->prefetch(*ahead);
  };
  const auto outcome = session.run(
      [&](int64_t step) {
        double data_wait = 0;
        if (!ahead) {
          fetch_ahead();
          data_wait += ahead_wait;
        }
        const data::Batch batch = std::move(*ahead);
        ahead.reset();
        const torch::Tensor targets = teacher ? teacher->targets(batch, device) : torch::Tensor();
        if (step + 1 < session.budget().total_steps) {
          fetch_ahead();  // the next batch's frames (loader threads) and targets (cache thread) load meanwhile
          data_wait += ahead_wait;
        }
        StepOutput out = distill_step(ctx, batch, targets);
        out.data_wait_s = data_wait;
        return out;
      },
      [&](checkpoints::SaveRequest& request) { save_sampler(ahead ? ahead_state : loader.state(), request); });
  if (teacher && session.is_rank0() && !teacher->summary().empty()) {
    std::cout << "[" << progress_name(config) << "] " << teacher->summary() << "\n";
  }
  return outcome == TrainingSession::Outcome::kFinished ? 0 : kRequeueExitCode;
}

}  // namespace chimera::trainer
