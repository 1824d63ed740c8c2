#pragma once
// `chimera pretrain-encoder`: the frame encoder's ViT alone, pre-trained by masked-image modelling
// (models/encoder_pretrainer.h) on frames of the training split, before any RPE training: the
// analogue of the paper's DINOv2 initialisation for simulators whose frames DINOv2 never saw.
// Each step samples train.batch_size sequences of pretrain.frames consecutive frames (the
// teacher's loader, so the sampler, resume and rank split are the teacher's) and masks
// pretrain.mask_ratio of every image's patches, per sample from (seed, step, episode).
// Checkpoints, resume, progress and metrics as in every stage (stage name "pretrain"). When the
// run finishes, rank 0 writes <pretrain.out>/encoder.pt: the ViT as a DINOv2-named state dict, which
// `model.encoder.weights` loads into every ViT of the teacher and the students.
#include <filesystem>

#include "trainer/config/config.h"
#include "trainer/teacher_stage.h"

namespace chimera::trainer {

// Where a finished pretrain-encoder run leaves its weights.
std::filesystem::path pretrained_encoder_path(const config::Config& config);

// Returns the process exit code: 0 finished, kRequeueExitCode stopped with a checkpoint.
int run_encoder_pretraining(const config::Config& config, const StageOptions& options = {});

}  // namespace chimera::trainer
