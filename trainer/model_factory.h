#pragma once
// Builds the models of models/ from a resolved config (`model.*` + `data.image_size`):
//   auto student = make_student(config);   // models::StudentModel, on CPU, float32
//   auto teacher = make_teacher(config);   // models::TeacherModel (LBHT or History Transformer)
// The student's memory is `model.student.kind` (models/student_memory.h).
// `model.encoder.weights` (a DINOv2 state dict) is loaded into every ViT of the model (the
// observation encoder's and the goal encoder's); `model.encoder.freeze` freezes them all.
#include <string>

#include "models/encoder_pretrainer.h"
#include "models/student_model.h"
#include "models/teacher_model.h"
#include "trainer/config/config.h"

namespace chimera {

models::ViTOptions vit_options(const config::Config& config);
models::ObservationEncoderOptions observation_encoder_options(const config::Config& config);
models::PoseDecoderOptions pose_decoder_options(const config::Config& config, int64_t memory_dim, bool mask_token);
models::StudentMemoryOptions student_memory_options(const config::Config& config);
models::StudentModelOptions student_options(const config::Config& config);

// Distillation rule (issue 14): a student memory is distilled iff its state is a bank of
// exactly model.teacher.tokens slots (kinaema; moog and ema when their slot count matches),
// each slot compared with its bottleneck token through a learned Linear(slot width ->
// model.teacher.dim) when the widths differ (identity for Kinaema). Flat states (gru, lru,
// xlstm) and other slot counts train with L_RPE only.
bool student_distillable(const config::Config& config);
// distill.weight, or 0 (with one warning on stderr) for a memory that cannot be distilled.
double effective_distill_weight(const config::Config& config);
// The student's name in reports (Table 1): "Chimera (ours)" / "Kinaema" for the Kinaema memory
// with / without L_dist, else the kind's name ("MooG", "LRU", "EMA", "xLSTM", "GRU"), with
// " (distilled)" when it was trained with L_dist.
std::string student_display_name(const config::Config& config);
models::TeacherModelOptions teacher_options(const config::Config& config);

// train.activation_checkpointing / train.recompute_chunk as the models' setting; make_student and
// make_teacher apply it (it acts only where gradients are recorded).
models::ActivationCheckpointing activation_checkpointing(const config::Config& config);

// `load_weights = false` skips model.encoder.weights (e.g. when a checkpoint is restored next).
models::StudentModel make_student(const config::Config& config, bool load_weights = true);
models::TeacherModel make_teacher(const config::Config& config, bool load_weights = true);
// The ViT of model.encoder.* with its masked-image-modelling head (`chimera pretrain-encoder`),
// starting from model.encoder.weights when set (e.g. DINOv2, to adapt it to the simulator).
models::EncoderPretrainer make_encoder_pretrainer(const config::Config& config, bool load_weights = true);

}  // namespace chimera
