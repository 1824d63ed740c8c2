#pragma once
// `chimera distill`: the Kinaema student trained over N segments of one
// sequence (DESIGN.md §5): at every segment end e_n the loss
// λ·L_dist(M_{e_n}, B̃_{e_n}) + L_RPE(queries at e_n); the memory is detached
// every `distill.bptt` steps (0 = the segment length) and each piece of the
// rollout is back-propagated as soon as it is complete, so activations of only
// one piece are alive at a time. λ = distill.weight = 0 is the Kinaema baseline
// (no teacher at all).
#include "trainer/config/config.h"
#include "trainer/teacher_stage.h"

namespace chimera::trainer {

int run_distillation(const config::Config& config, const StageOptions& options = {});

}  // namespace chimera::trainer
