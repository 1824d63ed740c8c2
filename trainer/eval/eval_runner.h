#pragma once
// `chimera eval`: runs every checkpoint of eval.checkpoints (any mix of
// teacher, Chimera student and Kinaema baseline) on the episodes of eval.split
// at each eval.seq_lens, and fills EvalResults (eval_results.h).
//
// Per model, sequence length T and episode (episodes sharded over ranks):
//   memory at the steps m of a grid (T/8, 2T/8, ..., T): the student runs once
//   recurrently and keeps snapshots (O(1) per step); the teacher runs on each
//   prefix o_1..o_m (all prefixes in one batch, key-padding masks);
//   queries at memory step m: the alternative views first seen at a step <= m
//   (eval.queries=observed: the observed frames 1..m, at most 64 of them),
//   ground truth = the query's pose in the agent's frame at step m.
// From these: Table 1 (m = T), accuracy vs query step at m = T, accuracy vs
// encoded length m, the (memory step, query step) matrix, and the memory
// stability N_t (at the longest length: the student's every step from its one
// rollout; the teacher's at the grid steps m, from its bottleneck on o_1..o_m and
// o_1..o_{m-1}). Counts are summed over ranks and the per-episode stability
// records gathered in episode order, so any world size gives the same numbers.
// Rank 0's return value is complete.
#include <functional>

#include "models/pose.h"
#include "trainer/config/config.h"
#include "trainer/eval/eval_results.h"

namespace chimera::trainer {

// Seams for tests; the defaults evaluate the models as they are.
struct EvalHooks {
  // Replaces a batch of model predictions before it is scored and saved:
  // (predicted (Q, 12) float64 on the CPU, ground truth of those Q queries) ->
  // (Q, 12). E.g. returning the ground truth makes a perfect predictor.
  std::function<torch::Tensor(const torch::Tensor& predicted, const models::RelativePose& truth)> predictions;
};

EvalResults run_evaluation(const config::Config& config, const EvalHooks& hooks = {});

// The whole `chimera eval`: run_evaluation, then rank 0 renders results.json,
// report.md and the figures into eval.out. Returns the exit code.
int run_eval_command(const config::Config& config);

}  // namespace chimera::trainer
