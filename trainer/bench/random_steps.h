#pragma once
// The training step of each stage on random inputs of the configured sizes, already on the
// device (no loader), shared by the benchmarks that time it (teacher-train, student-train,
// scaling-dp). Inputs are drawn once when the closure is made; every call reuses them.
#include <functional>

#include "data/batch.h"
#include "trainer/config/config.h"
#include "models/student_model.h"
#include "models/teacher_model.h"

namespace chimera::trainer {
class GradReducer;
}

namespace chimera::bench {

// The teacher's L_RPE + L_MIM at batch b, T = t frames, `queries` query images per sequence,
// under bf16 autocast when `bf16`: forward only (the caller back-propagates the loss).
std::function<torch::Tensor()> random_teacher_loss(models::TeacherModel teacher, const c10::Device& device, bool bf16,
                                                   int64_t b, int64_t t, int64_t queries);

// One distillation step (trainer::distill_step): a sequence of t steps (the paper's T) cut into
// N = distill.segments segments by the segment plan's rule (data/segment_plan.h), `queries` per
// segment end (0: the paper's density, as distill.queries 0 loads it: at end e every frame
// 0..e-1 with its frame index, then e alternative views), random B̃ targets when distill.weight > 0; forward and backward, the
// earlier pieces' backward under `reducer`'s no_sync when one is given (as `chimera distill`).
// Returns the step's (detached) loss. The closure keeps a pointer to `config`: it must outlive it.
std::function<torch::Tensor(trainer::GradReducer* reducer)> random_student_step(models::StudentModel student,
                                                                                const config::Config& config,
                                                                                const c10::Device& device, int64_t b,
                                                                                int64_t t, int64_t queries);
// The query images per sequence random_student_step asks at `ends` with `queries` per end.
int64_t student_step_queries(const std::vector<int64_t>& ends, int64_t queries);

// A batch as data::BatchBuilder makes it for the distiller, on the host: B samples of T frames
// (random pixels, odometry of 10 cm steps), Q valid random queries at each of `ends` (S: side).
data::Batch synthetic_batch(int64_t B, int64_t T, const std::vector<int64_t>& ends, int64_t S, int64_t Q);

}  // namespace chimera::bench
