#pragma once
// Accumulates the paper's memory-stability analyses (§5, Fig. 8) over episodes,
// from memory trajectories, into a MemoryStability (eval_results.h has the
// definitions of N_t and of the per-token accumulated change).
//
// Each episode is kept as a small record (its N_t values and token shares) with
// an order key; result() sums the records in key order. merge_over() gathers
// every rank's records, so an evaluation sharded over any number of ranks gives
// bit-identical numbers to a single rank (same additions in the same order).
#include <torch/types.h>

#include <cstdint>
#include <string>
#include <vector>

#include "trainer/eval/eval_results.h"

namespace chimera::launch {
class Communicator;
}

namespace chimera::trainer {

class MemoryStabilityAccumulator {
 public:
  // token_change_edges: histogram bin edges over the fraction f_b of total change
  // (strictly increasing, >= 2 values); empty = 40 bins over [0, 4/B] (uniform
  // updating puts every token at 1/B).
  explicit MemoryStabilityAccumulator(std::vector<double> token_change_edges = {});

  // memories (S, B, E) (or (S, B*E) for B=1 token): M at steps first_step ..
  // first_step+S-1, any dtype/device. N_t is added for t = first_step+1 .. ; eta
  // averages ||M_t||_1 over the given steps >= 1 (so pass M_0 with first_step = 0
  // for a recurrent student, and B~_1..B~_T with first_step = 1 for the teacher).
  // count_tokens=false leaves the token histogram alone (e.g. for episodes of
  // another length than the one the histogram describes).
  // order: where result() puts this episode (e.g. its index in the split);
  // -1 = after every episode added so far on this rank.
  void add_episode(const torch::Tensor& memories, int64_t first_step = 0, bool count_tokens = true, int64_t order = -1);

  // N_t at a few steps only, for a memory that is recomputed per prefix (the
  // non-causal teacher: B~_t is the bottleneck of o_1..o_t, with no B~_0):
  // at (K, B, E) = B~ at steps[k], before (K, B, E) = B~ at steps[k] - 1, steps
  // strictly increasing and >= 2. N_{steps[k]} = ||at[k] - before[k]||_1 / eta,
  // eta = mean ||B~_t||_1 over the distinct prefixes given (the sampled estimate
  // of the paper's (1/T) sum_t ||B~_t||_1). No token histogram (it needs every step).
  void add_sampled_episode(const std::vector<int64_t>& steps, const torch::Tensor& at, const torch::Tensor& before,
                           int64_t order = -1);

  // Collective over `comm` (every rank calls it, in the same order as its other
  // collectives): afterwards every rank holds all ranks' episodes.
  void merge_over(launch::Communicator& comm);

  MemoryStability result() const;

 private:
  struct Episode {
    int64_t order = 0;
    std::vector<int64_t> steps;       // steps t with an N_t value
    std::vector<double> update;       // N_t at those steps
    std::vector<double> token_share;  // f_b per token (empty: frozen memory or not counted)
    bool in_histogram = false;        // count_tokens was asked for
    bool sampled = false;             // from add_sampled_episode
  };
  void check_tokens(int64_t tokens);
  int64_t next_order(int64_t order) const;

  std::vector<double> edges_;  // as given (empty: chosen from the token count)
  std::vector<Episode> episodes_;
  int64_t tokens_ = 0;
};

}  // namespace chimera::trainer
