#include "trainer/bench/random_steps.h"

#include "data/segment_plan.h"

#include <memory>

#include "data/batch.h"
#include "launch/local_communicator.h"
#include "models/losses.h"
#include "trainer/autocast.h"
#include "trainer/distill_stage.h"

namespace chimera::bench {

std::function<torch::Tensor()> random_teacher_loss(models::TeacherModel teacher, const c10::Device& device, bool bf16,
                                                   int64_t b, int64_t t, int64_t queries) {
  const auto& o = teacher->options;
  const int64_t side = o.obs.vit.image_size, patch = o.decoder.goal_encoder.patch_size;
  const auto f = torch::TensorOptions().device(device);
  const auto images = torch::randn({b, t, 3, side, side}, f), odometry = torch::randn({b, t, 7}, f);
  const auto goals = torch::randn({b, queries, 3, side, side}, f), target = torch::randn({b, queries, 12}, f);
  const auto valid = torch::ones({b, queries}, f.dtype(torch::kBool));
  const auto mask = teacher->mim_mask(goals);
  return [=]() mutable {
    trainer::AutocastGuard autocast(device, bf16);
    const auto obs = teacher->encode_frames(images, odometry);
    const auto memory = teacher->memory(obs);
    const auto rpe = models::rpe_loss(teacher->decode(memory, goals).to(torch::kFloat32), target, valid);
    const auto mim = models::mim_loss(teacher->mim(memory, goals, mask).to(torch::kFloat32), goals, mask, patch);
    return rpe + mim;
  };
}

namespace {

// The query slots random_student_step gives the end after `end` frames: `queries`, or at the
// paper's density (0) those frames and as many alternative views.
int64_t queries_at_end(int64_t end, int64_t queries) { return queries > 0 ? queries : 2 * end; }

}  // namespace

std::function<torch::Tensor(trainer::GradReducer*)> random_student_step(models::StudentModel student,
                                                                        const config::Config& config,
                                                                        const c10::Device& device, int64_t b, int64_t t,
                                                                        int64_t queries) {
  const auto& o = student->options;
  const int64_t side = o.obs.vit.image_size, n = config.distill.segments, total = t;
  const auto ends = data::SegmentPlan(t, t, n).for_length(t).ends;
  const auto f = torch::TensorOptions().device(device);
  auto batch = std::make_shared<data::Batch>();
  batch->length = total;
  const auto u8 = f.dtype(torch::kUInt8);  // images as the loader gives them (normalized in the step)
  batch->rgb = torch::randint(0, 256, {b, total, side, side, 3}, u8);
  batch->odometry = torch::randn({b, total, 7}, f);
  for (int64_t end : ends) {
    const int64_t q = queries_at_end(end, queries), frames = queries > 0 ? 0 : end;
    data::QuerySet qs;
    qs.step = end - 1;
    qs.images =
        torch::cat({batch->rgb.narrow(1, 0, frames), torch::randint(0, 256, {b, q - frames, side, side, 3}, u8)}, 1);
    qs.translation = torch::randn({b, q, 3}, f);
    qs.rotation = torch::randn({b, q, 3, 3}, f);
    // On the host, as the loader gives them.
    qs.valid = torch::ones({b, q}, torch::kBool);
    qs.frame_index = torch::cat({torch::arange(frames).expand({b, frames}), torch::full({b, q - frames}, -1L)}, 1);
    qs.is_alt = qs.frame_index.lt(0);
    batch->queries.push_back(qs);
  }
  batch->segment_ends = ends;
  // B̃ per segment end, as read from the cache (float32 on the device).
  const auto targets =
      config.distill.weight > 0 ? torch::randn({n, b, o.memory.slots, o.memory.dim}, f) : torch::Tensor();
  // The normalisation of the query loss over ranks stays local: every rank has the same count.
  auto comm = std::make_shared<launch::LocalCommunicator>(device.type());
  const config::Config* cfg = &config;
  // One rollout for every call, so its CUDA graphs are captured once (train.graph_rollout).
  const auto rollout = trainer::make_training_rollout(config, student, device);
  return [=](trainer::GradReducer* reducer) {
    trainer::DistillStepContext ctx{student, cfg, device, cfg->distill.weight, reducer, comm.get(), rollout};
    return trainer::distill_step(ctx, *batch, targets).loss;
  };
}

int64_t student_step_queries(const std::vector<int64_t>& ends, int64_t queries) {
  int64_t total = 0;
  for (int64_t end : ends) total += queries_at_end(end, queries);
  return total;
}

data::Batch synthetic_batch(int64_t B, int64_t T, const std::vector<int64_t>& ends, int64_t S, int64_t Q) {
  data::Batch batch;
  batch.length = T;
  batch.rgb = torch::randint(0, 256, {B, T, S, S, 3}, torch::kUInt8);
  batch.odometry = torch::zeros({B, T, 7});
  batch.odometry.select(2, 3).fill_(1.0);  // identity quaternion (w, x, y, z)
  batch.odometry.select(2, 0).narrow(1, 1, T - 1).fill_(0.1);
  batch.poses = batch.odometry.clone();
  for (int64_t b = 0; b < B; ++b) {
    batch.episodes.push_back(b);
    batch.starts.push_back(0);
  }
  for (int64_t end : ends) {
    data::QuerySet q;
    q.step = end - 1;
    q.images = torch::randint(0, 256, {B, Q, S, S, 3}, torch::kUInt8);
    q.translation = torch::randn({B, Q, 3});
    q.rotation = torch::eye(3).expand({B, Q, 3, 3}).clone();
    q.is_alt = torch::zeros({B, Q}, torch::kBool);
    q.valid = torch::ones({B, Q}, torch::kBool);
    q.frame_index = torch::full({B, Q}, -1, torch::kInt64);
    batch.queries.push_back(std::move(q));
  }
  batch.segment_ends = ends;
  return batch;
}

}  // namespace chimera::bench
