#include "trainer/teacher_targets.h"

#include <torch/torch.h>

#include "checkpoints/checkpoint.h"
#include "checkpoints/checkpoint_store.h"
#include "data/host_to_device.h"
#include "data/image_norm.h"
#include "trainer/autocast.h"
#include "trainer/model_factory.h"

namespace chimera::trainer {

torch::Tensor bottleneck_at_ends(models::TeacherModel& teacher, const torch::Tensor& obs,
                                 const std::vector<int64_t>& ends) {
  const int64_t batch = obs.size(0), n = static_cast<int64_t>(ends.size());
  const int64_t longest = ends.back();
  // (N * B, e_N, D): prefix n of every sample, padded to the longest end.
  const auto prefixes = obs.narrow(1, 0, longest).unsqueeze(0).expand({n, batch, longest, obs.size(2)})
                            .reshape({n * batch, longest, obs.size(2)});
  // Through pinned memory: a blocking copy from pageable memory would synchronise the host with
  // the GPU once per live-teacher step.
  const auto lengths = data::to_device_async(torch::tensor(ends, torch::kInt64).repeat_interleave(batch), obs.device());
  const auto bottleneck = teacher->bottleneck(prefixes, lengths);  // (N * B, S, E)
  return bottleneck.view({n, batch, bottleneck.size(1), bottleneck.size(2)});
}

LiveTeacherTargets::LiveTeacherTargets(const std::string& checkpoint_path, const torch::Device& device, bool bf16)
    : bf16_(bf16) {
  if (checkpoint_path.empty()) {
    throw std::invalid_argument("distill.teacher_checkpoint is empty: distillation needs a trained teacher "
                                "(or set distill.weight=0 for the Kinaema baseline)");
  }
  const auto dir = checkpoints::CheckpointStore::resolve(checkpoint_path);
  const auto checkpoint = checkpoints::Checkpoint::open(dir);
  const auto teacher_config = config::parse_config(checkpoint.config(), dir.string() + "/manifest.yaml config");
  if (!teacher_config.model.teacher.bottleneck) {
    throw std::invalid_argument(dir.string() + ": is a History Transformer (model.teacher.bottleneck=false); "
                                "distillation needs an LBHT teacher");
  }
  teacher_ = make_teacher(teacher_config, /*load_weights=*/false);
  checkpoint.load_module("teacher", *teacher_);
  teacher_->to(device);
  teacher_->eval();
  for (auto& parameter : teacher_->parameters()) parameter.set_requires_grad(false);
  checkpoint_dir_ = dir.string();
}

LiveTeacherTargets::LiveTeacherTargets(models::TeacherModel teacher, const torch::Device& device, bool bf16)
    : teacher_(std::move(teacher)), checkpoint_dir_("(in memory)"), bf16_(bf16) {
  teacher_->to(device);
  teacher_->eval();
  for (auto& parameter : teacher_->parameters()) parameter.set_requires_grad(false);
}

torch::Tensor LiveTeacherTargets::targets(const data::Batch& batch, const torch::Device& device) {
  torch::NoGradGuard no_grad;
  const std::vector<int64_t>& ends = batch.segment_ends;
  AutocastGuard autocast(device, bf16_);
  const int64_t longest = ends.back();
  const auto images = data::normalize_on_device(batch.rgb.narrow(1, 0, longest), device);
  const auto odometry = batch.odometry.narrow(1, 0, longest).to(device, true);
  const auto obs = teacher_->encode_frames(images, odometry);
  return bottleneck_at_ends(teacher_, obs, ends).to(torch::kFloat32);
}

}  // namespace chimera::trainer
