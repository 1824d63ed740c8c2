#pragma once
// The student's recurrent inference step as one CUDA graph (DESIGN.md §8 "performance paths").
//
// One step of a rollout is
//   õ_t  = obs_encoder(image_t, odometry_t)          [only with options.encode_frame]
//   M_t  = update(M_{t-1}, õ_t)                       (B, S, E)
//   pose = decode(M_t, goals)  (B, Q, 12)             [only with options.queries > 0]
// On CUDA (and options.use_graph) the whole step is captured once into an at::cuda::CUDAGraph:
// static input buffers are allocated up front, warm-up runs on a side stream (so lazily
// initialised cuBLAS / SDPA state and the caching allocator settle before capture), the graph's
// memory comes from its own private pool, and each step() is a few input copies plus one replay
// (a few µs of CPU instead of hundreds of kernel launches). The state M lives in a static
// buffer that the graph updates in place. Elsewhere (CPU, or use_graph = false) the same step
// runs eagerly with identical results.
//
// bf16 weights (the default on CUDA with bf16): the step runs on a private inference copy of
// the model with bf16 weights and the Kinaema gate's hidden products fused
// (models/inference_copy.h), without autocast: no per-step weight casts, every weight read once
// at 2 bytes. The caller's model keeps its fp32 master weights; after changing them, call
// refresh_weights() (an in-place copy: the graph stays valid). bf16_weights = false runs on the
// caller's model under autocast instead (fp32 weights cast every step).
//
// The graph captures raw pointers to the parameters it runs on: do not move the model to another
// device/dtype or replace its parameters while a StudentStepGraph uses it (copying new values
// into them in place is fine; with bf16 weights, follow it by refresh_weights()). Inference only
// (runs under NoGradGuard).
//
//   StudentStepGraph step(student, {.batch = 1}, torch::kCUDA);
//   step.reset(student->init_memory(1));
//   for t: const auto& m = step.step(obs.select(1, t));   // (1, S, E), overwritten next step
#include <torch/torch.h>

#include <map>
#include <memory>
#include <vector>

#include "models/student_model.h"

namespace chimera::models {

struct StudentStepGraphOptions {
  int64_t batch = 1;
  bool encode_frame = false;  // step input = image (B, 3, H, W) + odometry (B, 7); else õ_t (B, obs_dim)
  int64_t queries = 0;        // goal images (B, Q, 3, H, W) decoded from M_t in the same step; 0 = none
  bool bf16 = true;           // bf16 on CUDA (fp32 master weights untouched); ignored elsewhere
  bool bf16_weights = true;   // with bf16: a private bf16 copy of the weights, no autocast; false =
                              // the model's own weights under bf16 autocast
  // Kinaema only, without encode_frame: the step input is project_observations(õ_t) (B, E) (the
  // memory-independent half of the correction layer), which project() computes for all steps.
  bool projected_obs = false;
  // CUDA, queries > 0: the goal images are encoded on a second stream beside the frame
  // encoding and the memory update (they do not depend on M_t), joined before the decode; in
  // the graph the two chains are parallel branches. Off by default until measured on a GPU.
  bool overlap_goals = false;
  int64_t warmup = 3;     // eager steps on a side stream before capture
  bool use_graph = true;  // false = eager even on CUDA (for comparisons)
};

class StudentStepGraph {
 public:
  // `copy`: with bf16 weights, an inference_copy of `model` to run on (graphs of several batch
  // sizes can share one); made here when null.
  StudentStepGraph(StudentModel model, const StudentStepGraphOptions& options, const torch::Device& device,
                   StudentModel copy = nullptr);
  ~StudentStepGraph();
  StudentStepGraph(const StudentStepGraph&) = delete;
  StudentStepGraph& operator=(const StudentStepGraph&) = delete;

  // Sets the state M (B, S, E) (copied).
  void reset(const torch::Tensor& memory);
  // One step. `input` is õ_t (B, obs_dim), or the image (B, 3, H, W) with encode_frame (then
  // `odometry` (B, 7) is required); `goals` (B, Q, 3, H, W) with queries > 0.
  // Returns the pose (B, Q, 12) when queries > 0, else the new memory M_t (B, S, E). Both are
  // static buffers, overwritten by the next step: clone what you keep.
  const torch::Tensor& step(const torch::Tensor& input, const torch::Tensor& odometry = {},
                            const torch::Tensor& goals = {});
  // The current state M_t (B, S, E) (static buffer; bf16 with bf16 weights).
  const torch::Tensor& memory() const;
  // projected_obs: obs (B, T, obs_dim) -> (B, T, E) for step(), in one matmul on the weights the
  // step runs on.
  torch::Tensor project(const torch::Tensor& obs);
  // bf16 weights: copies the model's current weights into the private copy (in place).
  void refresh_weights();
  // True when step() replays a CUDA graph.
  bool graphed() const;
  const StudentStepGraphOptions& options() const;
  // The model the step runs on: the bf16 copy with bf16 weights, else the caller's model.
  const StudentModel& runner() const;

 private:
  struct State;
  std::unique_ptr<State> s_;
};

// Memory trajectories M_0..M_T (clones) of observation tokens, one graph per batch size kept
// for reuse across calls (capture costs ~ a few eager steps; replay is launch-free). This is
// the function eval's recurrent rollout can call instead of its update loop:
//   StudentRollout rollout(student, device, bf16);
//   auto traj = rollout.run(obs (B, T, obs_dim), student->init_memory(B));   // T + 1 tensors
// For a Kinaema memory the observation half of the correction layer is computed for all T steps
// before the loop (StudentStepGraphOptions::projected_obs). With bf16 on CUDA the steps run on
// bf16 weights (bf16_weights, one private copy shared by every batch size); the memories come
// back in memory0's dtype.
class StudentRollout {
 public:
  StudentRollout(StudentModel model, const torch::Device& device, bool bf16, bool use_graph = true,
                 bool bf16_weights = true);
  ~StudentRollout();
  // obs (B, T, obs_dim), memory0 (B, S, E) -> {M_0, ..., M_T}, each (B, S, E).
  // keep_every > 1 keeps only M_0 and every keep_every-th memory (and the last).
  std::vector<torch::Tensor> run(const torch::Tensor& obs, const torch::Tensor& memory0, int64_t keep_every = 1);
  // Only the final memory M_T (no trajectory kept).
  torch::Tensor final_memory(const torch::Tensor& obs, const torch::Tensor& memory0);
  // bf16 weights: copies the model's current weights into the private copy (after training it).
  void refresh_weights();

 private:
  StudentStepGraph& graph_for(int64_t batch);
  StudentModel model_;
  torch::Device device_;
  bool bf16_, use_graph_, bf16_weights_;
  StudentModel copy_{nullptr};  // the bf16 inference copy, made by the first graph
  std::map<int64_t, std::unique_ptr<StudentStepGraph>> graphs_;
};

}  // namespace chimera::models
