#pragma once
// Accumulates the paper's memory-stability analyses (§5, Fig. 8) over episodes,
// from memory trajectories, into a MemoryStability (eval_results.h has the
// definitions of N_t and of the per-token accumulated change).
#include <torch/types.h>

#include <cstdint>
#include <vector>

#include "trainer/eval/eval_results.h"

namespace chimera::trainer {

class MemoryStabilityAccumulator {
 public:
  // token_change_edges: histogram bin edges over the fraction f_b of total change
  // (strictly increasing, >= 2 values); empty = 40 bins over [0, 4/B] chosen at the
  // first episode (uniform updating puts every token at 1/B).
  explicit MemoryStabilityAccumulator(std::vector<double> token_change_edges = {});

  // memories (S, B, E) (or (S, B*E) for B=1 token): M at steps first_step ..
  // first_step+S-1, any dtype/device. N_t is added for t = first_step+1 .. ; eta
  // averages ||M_t||_1 over the given steps >= 1 (so pass M_0 with first_step = 0
  // for a recurrent student, and B~_1..B~_T with first_step = 1 for the teacher).
  // count_tokens=false leaves the token histogram alone (e.g. for episodes of
  // another length than the one the histogram describes).
  void add_episode(const torch::Tensor& memories, int64_t first_step = 0, bool count_tokens = true);

  MemoryStability result() const;

 private:
  std::vector<double> update_sum_;     // indexed by step t
  std::vector<int64_t> update_count_;  // episodes contributing to step t
  std::vector<double> edges_;
  std::vector<int64_t> counts_;
  int64_t tokens_ = 0;
  int64_t episodes_ = 0;
  int64_t token_episodes_ = 0;
};

}  // namespace chimera::trainer
