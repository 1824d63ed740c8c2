#pragma once
// Model FLOPs of one training sequence (forward + backward = 3 x forward, the matrix products of
// models/model_stats.h), for MFU in training (chimera_mfu_ratio) and in `chimera bench`.
// Recomputation in backward is not counted: MFU measures the model's work, not the hardware's.
#include <cstdint>

#include "models/student_model.h"
#include "models/teacher_model.h"

namespace chimera::models {

// The LB(H)T teacher on a prefix of `frames` observations, `queries` goals decoded and
// MIM-reconstructed at its end.
double teacher_train_flops(const TeacherModelOptions& options, int64_t frames, int64_t queries);
// A student rolled out over `frames` steps and decoded at each of `segments` ends, `queries` goals
// over all of them (the ends may ask different numbers; each query's encoding counted, as a
// per-query model runs it).
double student_train_flops(const StudentModelOptions& options, int64_t frames, int64_t segments, int64_t queries);

// One image of the encoder's masked-image pre-training (ViT + the linear pixel head).
double encoder_pretrain_flops(const ViTOptions& vit);

}  // namespace chimera::models
