#include "trainer/pretrain_stage.h"

#include <torch/torch.h>

#include <iostream>

#include "data/host_to_device.h"
#include "data/image_norm.h"
#include "models/train_flops.h"
#include "models/vit_weights.h"
#include "trainer/autocast.h"
#include "trainer/model_factory.h"
#include "trainer/run_setup.h"
#include "trainer/sampler_checkpoint.h"
#include "trainer/sample_rng.h"
#include "trainer/runtime.h"
#include "trainer/training_session.h"

namespace chimera::trainer {
namespace {

data::BatchOptions pretrain_batch_options(const config::Config& config) {
  data::BatchOptions options;
  options.min_len = options.max_len = config.pretrain.frames;
  options.observed_queries = 0;  // frames only: no query views
  options.alt_queries = 0;
  return options;
}

}  // namespace

std::filesystem::path pretrained_encoder_path(const config::Config& config) {
  return std::filesystem::path(config.pretrain.out) / "encoder.pt";
}

int run_encoder_pretraining(const config::Config& config, const StageOptions& options) {
  const std::filesystem::path run_dir = config.pretrain.out;
  auto dataset = open_split(config, "train");
  torch::manual_seed(static_cast<uint64_t>(config.train.seed));
  auto model = make_encoder_pretrainer(config);
  const SessionSetup setup{"pretrain", run_dir, dataset->num_episodes(), config.pretrain.epochs, config.train.steps,
                           "", {}};
  model->to(training_device(config.train));
  TrainingSession session(config, setup, *model, "encoder");
  // Resume (or its refusal) before the run folder gets this run's config.yaml.
  const data::SamplerState start = resume_with_sampler(session);
  prepare_run_dir(config, run_dir, options.print_config);
  data::BatchLoader loader(dataset, sampler_options(config, dataset->num_episodes(), session.rank(),
                                                    session.world_size()),
                           pretrain_batch_options(config), loader_options(config), start);
  const torch::Device device = session.device();
  const int64_t patches = model->vit_->options.num_patches();
  const auto outcome = session.run(
      [&](int64_t step) {
        const data::Batch batch = loader.next();
        const int64_t b = batch.rgb.size(0), t = batch.rgb.size(1);
        const auto images = data::normalize_on_device(batch.rgb, device).flatten(0, 1);  // (B*T, 3, S, S)
        const auto mask = data::to_device_async(
            per_sample_patch_mask(batch.episodes, t, patches, config.pretrain.mask_ratio, config.train.seed, step),
            device);  // (B, T, P)
        torch::Tensor mim;
        {
          AutocastGuard autocast(device, config.train.bf16);
          mim = model->loss(images, mask.flatten(0, 1));
        }
        mim.backward();
        StepOutput out;
        out.loss = mim.detach();
        out.components = {{"mim", mim.detach()}};
        out.sequences = b;
        out.frames = b * t;
        out.flops = static_cast<double>(b * t) * models::encoder_pretrain_flops(model->vit_->options);
        out.data_wait_s = loader.last_data_wait_seconds();
        return out;
      },
      [&](checkpoints::SaveRequest& request) { save_sampler(loader, request); });
  if (outcome != TrainingSession::Outcome::kFinished) return kRequeueExitCode;
  if (session.is_rank0()) {
    const auto path = pretrained_encoder_path(config);
    models::write_state_dict(models::module_state_dict(*model->vit_), path.string() + ".tmp");
    std::filesystem::rename(path.string() + ".tmp", path);  // a file at the final name is complete
    std::cout << "[pretrain] wrote " << path.string() << " (model.encoder.weights loads it)" << std::endl;
  }
  return 0;
}

}  // namespace chimera::trainer
