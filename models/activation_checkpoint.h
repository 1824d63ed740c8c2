#pragma once
// Activation checkpointing (recompute in backward). LibTorch C++ has no torch.utils.checkpoint,
// so this is the reentrant variant written as a custom autograd Function:
//   outputs = checkpoint(fn, inputs, params)
// Forward runs fn(inputs) without recording a graph: nothing fn computes inside is kept for
// backward, only references to `inputs` (no copies) and the outputs themselves.
// Backward re-runs fn on detached aliases of the inputs with grad enabled, under the forward's
// autocast state (CPU and CUDA: enabled, dtype, cache flag) and RNG state (CPU generator and the
// CUDA generator of the inputs' device), then back-propagates the incoming gradients to the
// inputs AND to `params`, the parameters fn reads. The parameters are extra inputs of the node,
// so their gradients reach AccumulateGrad through the autograd engine (gradient hooks, e.g. the
// GradReducer's, fire exactly as without checkpointing).
//
// Every model in this repo has dropout 0 and draws no random numbers inside a checkpointed
// function (MIM masks are drawn outside), so the RNG restore is a safety net, not a need.
//
// Contract: fn is a pure function of (inputs, params, autocast, RNG); inputs are defined tensors
// that nobody modifies in place before backward (SavedVariable's version check says so if they
// are); fn's outputs are fresh tensors (not inputs or views of inputs). No double backward
// (create_graph). When grad mode is off or nothing in inputs/params requires grad, fn just runs.
//
// Cost: one extra forward of fn per backward. Under autocast the recompute casts the weights to
// bf16 again (its autocast cache is cleared when the recompute leaves autocast, as
// torch.utils.checkpoint does, so no stale cast outlives an optimizer step).
// Autocast caveat: the no-grad forward may put gradient-less weight casts in the caller's
// autocast cache (PyTorch issue 112583); do not use a parameter read inside fn again, with grad
// and outside any checkpoint, in the same autocast region. The models here never do.
#include <torch/torch.h>

#include <functional>
#include <vector>

namespace chimera::models {

using CheckpointFn = std::function<std::vector<torch::Tensor>(const std::vector<torch::Tensor>&)>;

std::vector<torch::Tensor> checkpoint(const CheckpointFn& fn, const std::vector<torch::Tensor>& inputs,
                                      const std::vector<torch::Tensor>& params);

// Single-output convenience.
torch::Tensor checkpoint1(const std::function<torch::Tensor(const std::vector<torch::Tensor>&)>& fn,
                          const std::vector<torch::Tensor>& inputs, const std::vector<torch::Tensor>& params);

// True when a checkpoint would record a node: grad mode on and something requires grad.
bool checkpoint_active(const std::vector<torch::Tensor>& inputs, const std::vector<torch::Tensor>& params);

// Where the models recompute instead of storing (config: train.activation_checkpointing and
// train.recompute_chunk; see TeacherModelImpl / StudentModelImpl::set_activation_checkpointing).
struct ActivationCheckpointing {
  // Every ViT (observation encoder over B*T frames, goal encoder over B*Q images): the whole
  // ViT is recomputed per chunk of `encoder_chunk` images, so only its output is stored.
  bool encoder = false;
  int64_t encoder_chunk = 256;
  // The sequence model: each teacher transformer block (stores its input only) and each
  // student recurrent update (the rollout stores the memory state per step only).
  bool sequence = false;
};

}  // namespace chimera::models
