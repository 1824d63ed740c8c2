#include "trainer/teacher_stage.h"

#include <torch/torch.h>

#include "data/host_to_device.h"
#include "data/image_norm.h"
#include "models/losses.h"
#include "models/train_flops.h"
#include "trainer/autocast.h"
#include "trainer/eval/validation.h"
#include "trainer/model_factory.h"
#include "trainer/run_setup.h"
#include "trainer/sampler_checkpoint.h"
#include "trainer/sample_rng.h"
#include "trainer/runtime.h"
#include "trainer/training_session.h"

namespace chimera::trainer {

data::BatchOptions teacher_batch_options(const config::Config& config) {
  data::BatchOptions options;
  options.min_len = config.train.min_len;
  options.max_len = config.train.max_len;
  options.length_ramp_batches = config.train.length_ramp_steps;
  options.length_hold_batches = config.train.length_hold_steps;
  options.segments = 1;  // queries at the end of the prefix
  options.observed_queries = config.train.queries / 2;
  options.alt_queries = config.train.queries - config.train.queries / 2;
  return options;
}

int run_teacher_training(const config::Config& config, const StageOptions& options) {
  const std::filesystem::path run_dir = config.train.out;
  auto dataset = open_split(config, "train");
  torch::manual_seed(static_cast<uint64_t>(config.train.seed));  // same initial weights on every run
  auto teacher = make_teacher(config);
  const SessionSetup setup{"teacher", run_dir, dataset->num_episodes(), config.train.epochs, config.train.steps, "", {}};
  teacher->to(training_device(config.train));  // before the session's reducer hooks it
  TrainingSession session(config, setup, *teacher, "teacher");
  session.set_validation(make_validation(config, live_teacher(teacher, config, config.train.max_len),
                                         config.train.max_len, session.device(), session.communicator()));
  // Resume (or its refusal) before the run folder gets this run's config.yaml.
  const data::SamplerState start = resume_with_sampler(session);
  prepare_run_dir(config, run_dir, options.print_config);
  data::BatchLoader loader(dataset, sampler_options(config, dataset->num_episodes(), session.rank(),
                                                    session.world_size()),
                           teacher_batch_options(config), loader_options(config), start);

  const torch::Device device = session.device();
  const int64_t patch = config.model.encoder.patch_size;
  const auto outcome = session.run(
      [&](int64_t step) {
        const data::Batch batch = loader.next();
        const data::QuerySet& q = batch.queries.back();
        const auto images = data::normalize_on_device(batch.rgb, device);  // (B, T, 3, S, S)
        auto odometry = batch.odometry;  // (B, T, 7)
        if (config.train.odometry_dropout > 0) {
          const auto dropped = per_sample_frame_mask(batch.episodes, batch.length, config.train.odometry_dropout,
                                                     config.train.seed, step);
          odometry = odometry.masked_fill(dropped.unsqueeze(-1), 0.0);
          odometry.select(-1, 3).masked_fill_(dropped, 1.0);  // identity: t = 0, q = (1, 0, 0, 0)
        }
        torch::Tensor query_translation = q.translation;  // (B, Q, 3)
        if (config.train.translation_scale_max > 1) {
          const auto scale = per_sample_log_uniform(batch.episodes, config.train.translation_scale_max,
                                                    config.train.seed, step);  // (B)
          odometry = odometry.clone();
          odometry.narrow(-1, 0, 3).mul_(scale.view({-1, 1, 1}));
          query_translation = query_translation * scale.view({-1, 1, 1});
        }
        odometry = odometry.to(device, true);
        const auto goals = data::normalize_on_device(q.images, device, q.valid);  // (B, Q, 3, S, S)
        // Packed on the device from the loader's pinned tensors (a host-made tensor would be pageable).
        const auto target = models::pack_pose12(query_translation.to(device, true), q.rotation.to(device, true));
        const auto valid = q.valid.to(device, true);
        const int64_t patches = (goals.size(3) / patch) * (goals.size(4) / patch);
        const auto mask = data::to_device_async(per_sample_patch_mask(batch.episodes, goals.size(1), patches,
                                                                      config.model.decoder.mim_mask_ratio,
                                                                      config.train.seed, step),
                                                device);
        torch::Tensor step_offsets;  // undefined when off: the plain indices
        if (config.train.timestep_offset_max > 0)
          step_offsets = data::to_device_async(
              per_sample_offsets(batch.episodes, config.train.timestep_offset_max, config.train.seed, step), device);
        // Each rank's share of the global mean over valid queries (ranks may have different counts).
        const double rpe_scale = global_mean_scale(q.valid, session.communicator());

        torch::Tensor rpe, mim;
        {
          AutocastGuard autocast(device, config.train.bf16);
          const auto obs = teacher->encode_frames(images, odometry);  // (B, T, D)
          const auto memory = teacher->memory(obs, {}, step_offsets);
          rpe = rpe_scale * models::rpe_loss(teacher->decode(memory, goals).to(torch::kFloat32), target, valid);
          mim = models::mim_loss(teacher->mim(memory, goals, mask).to(torch::kFloat32), goals, mask, patch);
        }
        const auto loss = config.train.rpe_weight * rpe + config.train.mim_weight * mim;
        loss.backward();

        StepOutput out;
        out.loss = loss.detach();
        out.components = {{"rpe", rpe.detach()}, {"mim", mim.detach()}};
        out.sequences = batch.rgb.size(0);
        out.frames = batch.rgb.size(0) * batch.length;
        out.flops = static_cast<double>(batch.rgb.size(0)) *
                    models::teacher_train_flops(teacher->options, batch.length, goals.size(1));
        out.data_wait_s = loader.last_data_wait_seconds();
        return out;
      },
      [&](checkpoints::SaveRequest& request) { save_sampler(loader, request); });
  return outcome == TrainingSession::Outcome::kFinished ? 0 : kRequeueExitCode;
}

}  // namespace chimera::trainer
