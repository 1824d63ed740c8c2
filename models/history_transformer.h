#pragma once
// The teacher's sequence model: LBHT (bottleneck = true) or the plain History Transformer.
//   x_t = input_proj(õ_t) + sinusoidal(t)                  t = 1..T (frame index in the episode)
//   LBHT: the S learned bottleneck tokens are appended after the T frames
//   layers pre-LN blocks, final norm
// Attention:
//   non-causal (paper): every token sees every *observed* frame 1..len_b (frames after len_b are
//     key-padded away, so a prefix of length t never sees frames > t) and every bottleneck token.
//   causal (ablation):  frame i sees frames j <= i only; bottleneck tokens see all observed frames
//     and all bottleneck tokens.
// Batched prefixes of different lengths: pass obs (B, T, obs_dim) padded to T and lengths (B);
// the results for sample b depend on obs[b, :lengths[b]] only.
// Output memory for the decoder: LBHT -> B̃_t (B, S, E); History Transformer -> the T frame
// tokens (B, T, E) with validity mask (each reshaped into E/decoder_dim decoder tokens).
#include <torch/torch.h>

#include "models/linear.h"

#include "models/pose_decoder.h"
#include "models/transformer_block.h"

namespace chimera::models {

struct HistoryTransformerOptions {
  int64_t obs_dim = 4160;
  int64_t dim = 3072;
  int64_t layers = 7;
  int64_t heads = 24;
  double mlp_ratio = 4.0;
  bool bottleneck = true;  // LBHT; false = History Transformer baseline
  int64_t tokens = 20;     // bottleneck tokens S (LBHT only)
  bool causal = false;
  double timestep_base = 10000.0;
};

struct HistoryTransformerOutput {
  torch::Tensor frames;      // (B, T, E) contextualised, final-normed frame tokens (padded rows are junk)
  torch::Tensor frame_valid; // (B, T) bool, t < lengths[b]
  torch::Tensor bottleneck;  // (B, S, E) B̃ (LBHT), undefined otherwise
};

class HistoryTransformerImpl : public torch::nn::Module {
 public:
  explicit HistoryTransformerImpl(const HistoryTransformerOptions& options);

  // obs (B, T, obs_dim), lengths (B) integer in [1, T] (undefined = all T).
  // first_step: episode index of obs[:, 0] (1 = the episode's first frame).
  HistoryTransformerOutput forward(const torch::Tensor& obs, const torch::Tensor& lengths = {},
                                   int64_t first_step = 1);
  // LBHT only: B̃ (B, S, E) of each sample's prefix obs[b, :lengths[b]].
  torch::Tensor bottleneck(const torch::Tensor& obs, const torch::Tensor& lengths = {});
  // What the pose decoder / MIM head attend to: LBHT -> {B̃, undefined}; HT -> {frames, frame_valid}.
  MemoryTokens memory(const torch::Tensor& obs, const torch::Tensor& lengths = {});

  HistoryTransformerOptions options;
  Linear input_proj_{nullptr};  // obs_dim -> E
  torch::Tensor bottleneck_tokens_;        // (S, E), LBHT only
  torch::nn::ModuleList blocks_{nullptr};
  torch::nn::LayerNorm norm_{nullptr};
};
TORCH_MODULE(HistoryTransformer);

}  // namespace chimera::models
