#pragma once
// Builds the models of models/ from a resolved config (`model.*` + `data.image_size`):
//   auto student = make_student(config);   // models::StudentModel, on CPU, float32
//   auto teacher = make_teacher(config);   // models::TeacherModel (LBHT or History Transformer)
// `model.encoder.weights` (a DINOv2 state dict) is loaded into every ViT of the model (the
// observation encoder's and the goal encoder's); `model.encoder.freeze` freezes them all.
#include "models/student_model.h"
#include "models/teacher_model.h"
#include "trainer/config/config.h"

namespace chimera {

models::ViTOptions vit_options(const config::Config& config);
models::ObservationEncoderOptions observation_encoder_options(const config::Config& config);
models::PoseDecoderOptions pose_decoder_options(const config::Config& config, int64_t memory_dim, bool mask_token);
models::StudentModelOptions student_options(const config::Config& config);
models::TeacherModelOptions teacher_options(const config::Config& config);

// `load_weights = false` skips model.encoder.weights (e.g. when a checkpoint is restored next).
models::StudentModel make_student(const config::Config& config, bool load_weights = true);
models::TeacherModel make_teacher(const config::Config& config, bool load_weights = true);

}  // namespace chimera
