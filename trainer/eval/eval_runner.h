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
// stability N_t. Counts are summed over ranks, so any world size gives the
// same numbers. Rank 0's return value is complete.
#include "trainer/config/config.h"
#include "trainer/eval/eval_results.h"

namespace chimera::trainer {

EvalResults run_evaluation(const config::Config& config);

// The whole `chimera eval`: run_evaluation, then rank 0 renders results.json,
// report.md and the figures into eval.out. Returns the exit code.
int run_eval_command(const config::Config& config);

}  // namespace chimera::trainer
