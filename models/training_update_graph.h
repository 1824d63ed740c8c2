#pragma once
// The student's recurrent update for TRAINING as two CUDA graphs (DESIGN.md §8 "performance
// paths"): the distillation rollout is ~200-800 sequential updates of a small state, thousands of
// kernel launches each way per update, so eagerly it is bound by the host, not the GPU.
//
// Each update M_t = update_prepared(M_{t-1}, p_t) becomes one autograd node that recomputes in
// backward (activation checkpointing: the rollout keeps only M_{t-1} and p_t per step):
//   forward  graph F: no grad       M_t = update_prepared(M_{t-1}, p_t)
//   backward graph G: recompute + vector-Jacobian product in one replay
//                     (dM_{t-1}, dp_t) = vjp(update_prepared, (M_{t-1}, p_t), dM_t)
//                     acc_k += dθ_k for every parameter θ_k of the memory
// Both are captured once (per batch size, after a few warm-up runs on a side stream) from the
// same code the model runs eagerly, under bf16 autocast when bf16 is on; each step is then a few
// copies into static buffers and one replay. G differentiates w.r.t. the parameters itself
// (torch::autograd::grad inside the capture) and accumulates their gradients in static buffers;
// one more node per backward, a "gradient sink" that every update node of the rollout depends
// on, hands those sums to autograd after the last of them has run. So the parameters get their
// gradients through AccumulateGrad as usual (one per parameter per backward, not per step),
// summed with any other use of them, and gradient hooks (the GradReducer's) fire as without
// graphs: callers change nothing but the update call.
//
// Elsewhere (CPU, or use_graph = false) the same two bodies run eagerly: identical structure
// and numbers, so CPU tests cover everything but the capture.
//
// Contract: as models/activation_checkpoint.h (update_prepared is pure: no dropout, no RNG),
// plus the CUDA-graph rules of models/student_step_graph.h: the parameters stay where they are
// (values may change in place, e.g. by the optimizer); the batch size is fixed per instance
// (use one per batch size, see TrainingRollout). The state's dtype is fixed by the first
// memory given (M_0), the prepared input's by the first p_t.
//
// bf16 weights (the default with bf16 on CUDA): autocast casts every matmul weight to bf16 at each
// use, i.e. twice per step (forward, recompute) for ~all of the memory's bytes. The graphs run on
// a copy whose Linear / GRUCell weights are bf16 (the rest fp32), refreshed in place at the first
// update of every backward (the optimizer steps between backwards) and whenever the master weights'
// version counters moved: the same bf16 operands, so the same results, and the gradients w.r.t.
// the copy are accumulated in fp32 for the masters.
//
//   TrainingUpdateGraph g(student, {.batch = 32}, device, memory0, prepared.select(1, 0));
//   for t: m = g.update(m, prepared.select(1, t));       // m carries a grad_fn
//   loss.backward();                                      // .grad() of every parameter set
#include <torch/torch.h>

#include <map>
#include <memory>

#include "models/student_model.h"

namespace chimera::models {

struct TrainingUpdateGraphOptions {
  int64_t batch = 1;
  bool bf16 = true;       // bf16 autocast on CUDA (fp32 master weights); ignored elsewhere
  bool bf16_weights = true;  // with bf16: run on a copy whose matmul weights are bf16, refreshed when
                             // the master weights change (same numbers, no per-step weight casts)
  int64_t warmup = 3;     // eager forward+backward runs on a side stream before capture
  bool use_graph = true;  // false = the same bodies eagerly, even on CUDA (for comparisons)
};

class TrainingUpdateGraph {
 public:
  // memory_example (B, state...) and prepared_example (B, P) fix shapes and dtypes (values unused).
  TrainingUpdateGraph(StudentModel model, const TrainingUpdateGraphOptions& options, const torch::Device& device,
                      const torch::Tensor& memory_example, const torch::Tensor& prepared_example);
  ~TrainingUpdateGraph();
  TrainingUpdateGraph(const TrainingUpdateGraph&) = delete;
  TrainingUpdateGraph& operator=(const TrainingUpdateGraph&) = delete;

  // memory (B, state...), prepared (B, P) -> M_t (B, state...), a fresh tensor. With grad mode on,
  // it has a grad_fn whose backward replays G; otherwise it just replays F. Every update between
  // two backwards shares one gradient sink: run one backward over them (as a detached piece of
  // rollout is), not several partial ones.
  torch::Tensor update(const torch::Tensor& memory, const torch::Tensor& prepared);
  // True when update() and its backward replay CUDA graphs.
  bool graphed() const;

  struct State;  // shared with the autograd nodes (they keep it alive)

 private:
  c10::intrusive_ptr<State> s_;
  torch::Tensor token_;  // the current gradient sink's output (not in State: no reference cycle)
  int64_t token_generation_ = -1;
};

// The training rollout's updates for any batch size: one TrainingUpdateGraph per batch size,
// made on first use and kept (capture costs a few eager steps).
//   TrainingRollout rollout(student, device, bf16);
//   m = rollout.update(m, p_t);  ...  loss.backward();
class TrainingRollout {
 public:
  TrainingRollout(StudentModel model, const torch::Device& device, bool bf16, bool use_graph = true,
                  bool bf16_weights = true);
  ~TrainingRollout();
  torch::Tensor update(const torch::Tensor& memory, const torch::Tensor& prepared);
  bool graphed() const;  // the last update() used a CUDA graph

 private:
  StudentModel model_;
  torch::Device device_;
  bool bf16_, use_graph_, bf16_weights_;
  TrainingUpdateGraph* last_ = nullptr;
  std::map<int64_t, std::unique_ptr<TrainingUpdateGraph>> graphs_;
};

}  // namespace chimera::models
