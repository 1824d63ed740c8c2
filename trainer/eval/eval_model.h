#pragma once
// A model as `chimera eval` scores it (eval_runner.h), from a checkpoint or from the live weights of
// a training run (its validation, trainer/eval/validation.h), and the queries it answers: both paths
// produce memories, pick queries and decode them with the same code, so a validation point equals
// `chimera eval` of the checkpoint saved at that step.
#include <memory>
#include <string>
#include <vector>

#include "models/pose.h"
#include "models/student_model.h"
#include "models/student_step_graph.h"
#include "models/teacher_model.h"
#include "trainer/config/config.h"
#include "trainer/eval/eval_results.h"

namespace chimera::data {
class EpisodeDataset;
class EpisodeFile;
}  // namespace chimera::data

namespace chimera::trainer {

// One model ready to produce memories and decode queries (eval mode, on its device).
struct LoadedModel {
  ModelResult result;  // name, kind, path, sha, memory size
  models::TeacherModel teacher{nullptr};
  models::StudentModel student{nullptr};
  // The student's recurrent rollout: one CUDA graph per step on GPU (launch-free replay),
  // the same eager update elsewhere. With bf16 (eval.precision) the rollout runs on a bf16 copy
  // of the weights (models/inference_copy.h, refreshed by refresh()) and returns fp32 memories; the
  // rest of eval (frame encoding, decoding) stays fp32.
  std::shared_ptr<models::StudentRollout> rollout;

  // A live model's weights changed (training): the bf16 rollout copies them again.
  void refresh();
};

// The checkpoint at `path` (a run folder or a checkpoint folder). longest: the longest evaluated
// length (the History Transformer's memory is that many frame tokens).
LoadedModel load_model(const std::string& path, const torch::Device& device, bool bf16, int64_t longest);
// The model a run with `config` trains, shared (not copied): scored as load_model would score
// its checkpoint. The caller switches it to eval() and back.
LoadedModel live_teacher(models::TeacherModel teacher, const config::Config& config, int64_t longest);
LoadedModel live_student(models::StudentModel student, const config::Config& config, const torch::Device& device,
                         bool bf16);

// The episodes scored at length T, in order: the first `limit` (0 = all) of `dataset` that are at
// least T steps long. Throws naming `split` (e.g. "eval.split=test") and its file when there is none.
std::vector<int64_t> episodes_at_least(data::EpisodeDataset& dataset, const std::string& split, int64_t length,
                                       int64_t limit);

// eval.precision resolved on this device: auto = train.bf16 on GPU; bf16 on the CPU is an error.
bool rollout_in_bf16(const config::Config& config, const torch::Device& device);

// The memories of one episode at the grid steps: tokens (G, S, E); for the History
// Transformer the frame tokens of each prefix, (G, T, E) with valid (G, T) marking frames
// 1..m of row m (undefined otherwise). With `stability`, also what the stability analysis
// needs: the student's whole trajectory M_0..M_T (one rollout), or the teacher's bottleneck
// at m - 1 for every grid step m >= 2 (the teacher is non-causal: B~_{m-1} is its own prefix).
struct EpisodeMemories {
  models::MemoryTokens at_grid;
  torch::Tensor trajectory;                  // (T + 1, S, E) student only
  std::vector<int64_t> sampled_steps;        // teacher: grid steps m >= 2
  torch::Tensor sampled_at, sampled_before;  // teacher: (K, S, E) B~_m and B~_{m-1}
};
// images (1, T, 3, S, S) normalised, odometry (1, T, 7), grid: increasing steps in [1, T].
EpisodeMemories memories_of(LoadedModel& model, const torch::Tensor& images, const torch::Tensor& odometry,
                            const std::vector<int64_t>& grid, bool stability);

// Decodes `goals` (Q, 3, H, W) from the memory at grid step g -> (Q, 12).
torch::Tensor decode(LoadedModel& model, const models::MemoryTokens& at_grid, int64_t g, const torch::Tensor& goals);

// The queries answerable from M_m (m 1-based): their indices among the episode's candidates, their
// images (n, 3, S, S) normalised on the device, their true poses in the agent's frame at step m
// (float64, CPU) and the step each became answerable.
struct StepQueries {
  std::vector<int64_t> indices;
  torch::Tensor goals;
  models::RelativePose truth;
  torch::Tensor steps;  // (n,) int64
  bool empty() const { return indices.empty(); }
};

// The candidate queries of one episode's first `length` steps: its alternative views (each
// answerable from the step it was first seen), or with `observed` the observed frames
// themselves (at most kMaxObservedQueries of them per step, evenly spaced).
class EpisodeQueries {
 public:
  static constexpr int64_t kMaxObservedQueries = 64;
  EpisodeQueries(data::EpisodeFile& file, int64_t local, int64_t length, bool observed);
  StepQueries at(int64_t m, const torch::Device& device) const;

 private:
  data::EpisodeFile& file_;
  int64_t local_;
  bool observed_;
  torch::Tensor poses_;        // (length, 7) float64, the agent's absolute poses
  torch::Tensor query_steps_;  // (A,) int64, 1-based
  torch::Tensor query_poses_;  // (A, 7) float64
};

}  // namespace chimera::trainer
