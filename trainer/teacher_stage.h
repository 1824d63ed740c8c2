#pragma once
// `chimera train-teacher`: the LBHT (or History Transformer with
// model.teacher.bottleneck=false) trained with L_RPE + L_MIM on sequences of
// T ~ U[train.min_len, train.max_len], queries at the end of the prefix.
#include "data/batch_builder.h"
#include "trainer/config/config.h"

namespace chimera::trainer {

struct StageOptions {
  bool print_config = true;  // rank 0 says where the resolved config is written (RUN/config.yaml)
};

// The teacher's batches: T ~ U[train.min_len, train.max_len] after its length curriculum,
// train.queries views (half observed, half alternative) at the end of the prefix.
data::BatchOptions teacher_batch_options(const config::Config& config);

// Returns the process exit code: 0 finished, kRequeueExitCode stopped with a checkpoint.
int run_teacher_training(const config::Config& config, const StageOptions& options = {});

}  // namespace chimera::trainer
