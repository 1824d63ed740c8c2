#pragma once
// `chimera distill`: the Kinaema student trained over N segments of one
// sequence (DESIGN.md §5): at every segment end e_n the loss
// λ·L_dist(M_{e_n}, B̃_{e_n}) + L_RPE(queries at e_n); the memory is detached
// every `distill.bptt` steps (0 = the segment length) and each piece of the
// rollout is back-propagated as soon as it is complete, so activations of only
// one piece are alive at a time. λ = distill.weight = 0 is the Kinaema baseline
// (no teacher at all). The targets B̃ come from the teacher-target cache
// (distill.teacher=cache, read ahead by a background thread one batch early)
// or from a frozen teacher run live (distill.teacher=live).
#include <memory>
#include <vector>

#include "data/batch.h"
#include "launch/communicator.h"
#include "models/student_model.h"
#include "trainer/config/config.h"
#include "trainer/teacher_stage.h"
#include "trainer/training_session.h"

namespace chimera::models {
class TrainingRollout;
}

namespace chimera::trainer {

class GradReducer;

int run_distillation(const config::Config& config, const StageOptions& options = {});

// The forward and backward of one distillation step (shared with `chimera bench cache`).
struct DistillStepContext {
  models::StudentModel student{nullptr};
  const config::Config* config = nullptr;
  torch::Device device{torch::kCPU};
  double weight = 0;                     // λ
  GradReducer* reducer = nullptr;        // null: no all-reduce to hold back between pieces
  launch::Communicator* comm = nullptr;  // for the global query normalization
  // The recurrent updates as graphed nodes (train.graph_rollout; make_training_rollout), or null:
  // the model's own update.
  std::shared_ptr<models::TrainingRollout> rollout;
};

// train.graph_rollout for `device`: auto = CUDA only, on = also CPU (eager), off = none.
bool graph_rollout_enabled(const config::Config& config, const torch::Device& device);
// The rollout graph_rollout_enabled asks for, else null.
std::shared_ptr<models::TrainingRollout> make_training_rollout(const config::Config& config,
                                                               const models::StudentModel& student,
                                                               const torch::Device& device);
// True when distill_step runs the goal encoder once over the window's frames for every end's
// observed queries instead of once per query: at the paper's density (distill.queries 0) each
// frame is a query at every later end, so T passes replace Σ e_n, with the same values and
// gradients. Needs the rollout detached at the segment ends only (`bptt` 0, the default), where
// every piece ends with a loss, and more observed-frame queries than frames.
bool shares_frame_goal_encoding(const data::Batch& batch, int64_t bptt);
// At the batch's segment ends e_n (Batch::segment_ends); targets: (N, B, S, E) on ctx.device, or
// undefined when λ = 0.
StepOutput distill_step(DistillStepContext& ctx, const data::Batch& batch, const torch::Tensor& targets);

}  // namespace chimera::trainer
