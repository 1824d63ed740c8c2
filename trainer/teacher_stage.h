#pragma once
// `chimera train-teacher`: the LBHT (or History Transformer with
// model.teacher.bottleneck=false) trained with L_RPE + L_MIM on sequences of
// T ~ U[train.min_len, train.max_len], queries at the end of the prefix.
#include "trainer/config/config.h"

namespace chimera::trainer {

struct StageOptions {
  bool print_config = true;  // rank 0 prints the resolved config at start
};

// Returns the process exit code: 0 finished, kRequeueExitCode stopped with a checkpoint.
int run_teacher_training(const config::Config& config, const StageOptions& options = {});

}  // namespace chimera::trainer
