#pragma once
// The machinery every training stage shares (teacher training, distillation,
// the Kinaema baseline), so a stage only says how to compute its losses:
//
//   TrainingSession session(config, {"teacher", run_dir, episodes, ...}, *model, "teacher");
//   auto ckpt = session.resume();            // checkpoint.resume = "" | auto | PATH
//   if (ckpt) sampler.restore(...);          // the stage restores its own state
//   auto outcome = session.run(
//       [&](int64_t step) { ...forward, backward...; return StepOutput{...}; },
//       [&](checkpoints::SaveRequest& r) { r.rank_blobs["sampler"] = ...; });
//
// Per optimizer step: learning rate from the schedule; the stage's forward and
// backward (gradients all-reduced by the overlapped GradReducer while backward
// runs); finalize; global-norm clipping; a non-finite loss or gradient skips the
// step on the device (FusedAdamW::step_unless; BadStepGuard stops a diverged run); AdamW. No
// host synchronisation per step: the step's loss, gradient norm and skip flag reach the host
// during the next step (HostReadback), for the progress line and Prometheus metrics; checkpoint
// every `checkpoint.every_steps`, at the end, and when any rank got SIGTERM /
// SIGUSR1 or `train.max_minutes` ran out — then run() returns kStopped and the
// CLI exits with kRequeueExitCode (trainer/runtime.h) so a SLURM script requeues the job. With a validation
// (set_validation, validation.every_steps > 0): the held-out curve in RUN/validation.jsonl every
// that many steps and at the end, and with validation.patience a checkpointed, finished stop at its
// plateau (trainer/eval/validation_curve.h), which a rerun with checkpoint.resume=auto keeps.
#include <chrono>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <torch/nn/module.h>

#include "checkpoints/checkpoint.h"
#include "checkpoints/save_request.h"
#include "launch/communicator.h"
#include "trainer/bad_step_guard.h"
#include "trainer/config/config.h"
#include "trainer/lr_schedule.h"
#include "trainer/progress_log.h"
#include "trainer/step_budget.h"
#include "trainer/eval/validation_curve.h"

namespace chimera::checkpoints {
class Checkpointer;
class FolderLock;
}
namespace chimera::monitoring {
class Monitor;
class TrainingMetrics;
}

namespace chimera::trainer {

class FusedAdamW;
class GradReducer;

// What a stage's step computed on this rank (all scalars detached).
struct StepOutput {
  torch::Tensor loss;                               // the optimized loss, local mean
  std::map<std::string, torch::Tensor> components;  // e.g. rpe, mim, dist (local means)
  int64_t sequences = 0;  // sequences this rank processed
  int64_t frames = 0;     // frames this rank encoded
  double data_wait_s = 0;  // time blocked waiting for the batch
  double flops = 0;  // model FLOPs of this rank's step (models/train_flops.h); 0 = not counted, no MFU
};

struct SessionSetup {
  std::string stage;  // teacher | distill | pretrain (the metrics' stage label)
  std::filesystem::path run_dir;
  int64_t train_episodes = 0;  // size of the training set (for epochs -> steps)
  int64_t epochs = 1;
  int64_t steps = 0;  // > 0 overrides epochs
  std::string log_name;  // the progress lines' prefix, e.g. chimera | kinaema ("" = stage)
  std::vector<std::string> log_components;  // the loss components the progress line shows ({} = all)
};

class TrainingSession {
 public:
  enum class Outcome { kFinished, kStopped };

  // `module` holds every trainable parameter of the stage and is already on device().
  TrainingSession(const config::Config& config, SessionSetup setup, torch::nn::Module& module,
                  std::string module_name);
  ~TrainingSession();

  // Restores model, optimizer, step and this rank's RNG from checkpoint.resume;
  // returns the checkpoint (for the stage's own state) or nothing on a fresh start.
  std::optional<checkpoints::Checkpoint> resume();

  // `validate` runs on every rank with the module in eval mode and returns the same point on each
  // (trainer/eval/validation.h); ignored when validation.every_steps is 0.
  void set_validation(std::function<ValidationPoint(int64_t step)> validate) { validate_ = std::move(validate); }

  Outcome run(const std::function<StepOutput(int64_t step)>& compute,
              const std::function<void(checkpoints::SaveRequest&)>& add_state = {});

  torch::Device device() const { return device_; }
  int rank() const;
  int world_size() const;
  bool is_rank0() const { return rank() == 0; }
  const StepBudget& budget() const { return budget_; }
  int64_t start_step() const { return start_step_; }
  // The rank of the resumed checkpoint whose per-rank state (RNG, sampler blob) this rank restores:
  // its own on the same world size, rank 0's on another.
  int restore_rank() const { return restore_rank_; }
  GradReducer& reducer() { return *reducer_; }
  launch::Communicator& communicator() { return *comm_; }
  // This rank's metrics facade, or null when monitoring is off (stages report their own counters).
  monitoring::TrainingMetrics* metrics();
  // Epoch of an optimizer step (0-based).
  int64_t epoch_of(int64_t step) const { return step / budget_.steps_per_epoch; }

 private:
  struct PendingStep;
  void save(int64_t steps_done, const std::function<void(checkpoints::SaveRequest&)>& add_state);
  // Throws naming the first non-finite parameter: such weights are never written as a checkpoint.
  void require_finite_weights(int64_t steps_done) const;
  bool time_is_up() const;
  // Reads a step's numbers (loss, components, grad norm, skip flag), undoes the optimizer's step
  // count when the device skipped it, logs it and updates the metrics.
  void resolve(PendingStep& pending);
  // Validates after `steps_done` steps, records the point (rank 0) and returns whether every rank
  // agrees the curve has reached its plateau.
  bool validate(int64_t steps_done);
  const std::string& progress_name() const { return setup_.log_name.empty() ? setup_.stage : setup_.log_name; }
  std::string plateau_note() const;  // "best validation rpe_loss 0.41 at step 600"
  bool validation_on() const { return validate_ && config_.validation.every_steps > 0; }

  const config::Config& config_;
  SessionSetup setup_;
  torch::nn::Module& module_;
  std::string module_name_;
  torch::Device device_{torch::kCPU};
  launch::CommunicatorPtr comm_;      // tensors on device_
  launch::CommunicatorPtr cpu_comm_;  // small host-side agreements (stop flag, checkpoints)
  std::unique_ptr<FusedAdamW> optimizer_;
  StepBudget budget_;
  std::unique_ptr<CosineSchedule> schedule_;
  std::unique_ptr<GradReducer> reducer_;
  std::unique_ptr<checkpoints::FolderLock> lock_;  // rank 0: one process per run folder
  std::unique_ptr<checkpoints::Checkpointer> checkpointer_;
  std::unique_ptr<monitoring::Monitor> monitor_;
  std::unique_ptr<ProgressLog> progress_;
  BadStepGuard guard_;
  std::function<ValidationPoint(int64_t step)> validate_;
  std::unique_ptr<ValidationCurve> curve_;  // rank 0, while validating
  int64_t start_step_ = 0;
  int restore_rank_ = 0;
  double peak_flops_ = 0;  // what MFU is measured against (0: no MFU)
  std::chrono::steady_clock::time_point started_;
};

}  // namespace chimera::trainer
