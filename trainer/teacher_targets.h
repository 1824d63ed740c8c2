#pragma once
// Where the distiller gets the teacher's bottleneck targets B̃_{e_n} for the
// segment ends of a batch: a frozen teacher run live (this file) or the
// teacher-serving cache built by `chimera build-cache`.
#include <memory>
#include <string>
#include <vector>

#include <torch/types.h>

#include "data/batch.h"
#include "models/teacher_model.h"
#include "trainer/config/config.h"

namespace chimera::trainer {

class TeacherTargets {
 public:
  virtual ~TeacherTargets() = default;
  // At the batch's segment ends e_1 < ... < e_N (Batch::segment_ends, frame counts):
  // -> (N, B, S, E) float32 on `device`, no grad.
  virtual torch::Tensor targets(const data::Batch& batch, const torch::Device& device) = 0;
  // Announces the batch that comes after the current one, so a source that can
  // read ahead (the cache) does it while the current step runs. Default: nothing.
  virtual void prefetch(const data::Batch& /*next*/) {}
  // One line about what the source did (e.g. cache reads), printed at the end; "" = nothing.
  virtual std::string summary() const { return ""; }
};

// Runs a frozen teacher (eval mode, no grad) on every prefix o_1..o_{e_n} of the batch.
// Frames are encoded once; the N prefixes go through the transformer as one batch
// with key-padding masks.
class LiveTeacherTargets : public TeacherTargets {
 public:
  // Loads the teacher from `checkpoint` (a checkpoint folder or a run folder, whose
  // latest valid checkpoint is used); its architecture comes from the config stored
  // in that checkpoint.
  LiveTeacherTargets(const std::string& checkpoint, const torch::Device& device, bool bf16);
  // A teacher already in memory (benchmarks, tests): moved to `device`, frozen.
  LiveTeacherTargets(models::TeacherModel teacher, const torch::Device& device, bool bf16);

  torch::Tensor targets(const data::Batch& batch, const torch::Device& device) override;

  models::TeacherModel& teacher() { return teacher_; }
  const std::string& checkpoint_dir() const { return checkpoint_dir_; }

 private:
  models::TeacherModel teacher_{nullptr};
  std::string checkpoint_dir_;
  bool bf16_;
};

// The targets of `teacher` for prefixes of already-encoded frames:
// obs (B, T, D), ends (N) -> (N, B, S, E).
torch::Tensor bottleneck_at_ends(models::TeacherModel& teacher, const torch::Tensor& obs,
                                 const std::vector<int64_t>& ends);

}  // namespace chimera::trainer
