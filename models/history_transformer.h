#pragma once
// The teacher's sequence model: LBHT (bottleneck = true) or the plain History Transformer.
//   x_t = input_proj(õ_t) + sinusoidal(i_t + offset_b)
//   timestep index i_t (frame t = 1..T of sample b, prefix length len_b):
//     absolute: i_t = t            (the frame's index in the episode)
//     age:      i_t = len_b − t    (steps before the newest frame: the newest is always 0, so a
//                                   longer history than in training only adds older indices)
//   offset_b: 0, or per sample in training (random offsets, so indices past the longest training
//   length are seen before a longer test sequence needs them)
//   pose_embedding (ablation): obs ends in kFramePoseChannels = 7 channels, each frame's pose p_t
//     in the sequence's first frame (integrated from the odometry, TeacherModel::encode_frames);
//     x_t += pose_embed(p_newest^-1 ∘ p_t), the frame's pose relative to the prefix's newest frame
//     (translation in metres), so every heading it reads lies in [-pi, pi] whatever the turn per
//     step, as the age index makes every age one seen in training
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
#include "models/mlp.h"

#include "models/pose_decoder.h"
#include "models/transformer_block.h"

namespace chimera::models {

// Channels of the frame pose (t xyz, q wxyz) at the end of obs when pose_embedding is on.
inline constexpr int64_t kFramePoseChannels = 7;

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
  bool timestep_age = false;  // index frames by age (len_b − t) instead of t; see above
  bool pose_embedding = false;  // obs_dim includes the kFramePoseChannels frame pose; see above
};

struct HistoryTransformerOutput {
  torch::Tensor frames;      // (B, T, E) contextualised, final-normed frame tokens (padded rows are junk)
  torch::Tensor frame_valid; // (B, T) bool, t < lengths[b]
  torch::Tensor bottleneck;  // (B, S, E) B̃ (LBHT), undefined otherwise
};

// poses (B, T, 7) in one frame, lengths (B) (undefined = all T) -> (B, T, 7): each pose in the
// frame of sample b's newest pose poses[b, lengths[b] - 1], computed in float32.
torch::Tensor poses_relative_to_newest(const torch::Tensor& poses, const torch::Tensor& lengths = {});

class HistoryTransformerImpl : public torch::nn::Module {
 public:
  explicit HistoryTransformerImpl(const HistoryTransformerOptions& options);

  // obs (B, T, obs_dim), lengths (B) integer in [1, T] (undefined = all T).
  // first_step: episode index of obs[:, 0] (1 = the episode's first frame).
  // step_offsets (B) integer >= 0 added to every index of sample b (undefined = none).
  HistoryTransformerOutput forward(const torch::Tensor& obs, const torch::Tensor& lengths = {},
                                   int64_t first_step = 1, const torch::Tensor& step_offsets = {});
  // LBHT only: B̃ (B, S, E) of each sample's prefix obs[b, :lengths[b]].
  torch::Tensor bottleneck(const torch::Tensor& obs, const torch::Tensor& lengths = {});
  // What the pose decoder / MIM head attend to: LBHT -> {B̃, undefined}; HT -> {frames, frame_valid}.
  MemoryTokens memory(const torch::Tensor& obs, const torch::Tensor& lengths = {},
                      const torch::Tensor& step_offsets = {});
  // The timestep index of every frame before offsets, as above: (B, T) long (or (1, T) when
  // absolute). lengths undefined = all T.
  torch::Tensor timestep_index(int64_t batch, int64_t frames, const torch::Tensor& lengths, int64_t first_step,
                               torch::Device device) const;

  HistoryTransformerOptions options;
  Linear input_proj_{nullptr};  // obs_dim (less the frame pose) -> E
  Mlp pose_embed_{nullptr};     // pose_embedding only: 7 -> E -> E
  torch::Tensor bottleneck_tokens_;        // (S, E), LBHT only
  torch::nn::ModuleList blocks_{nullptr};
  torch::nn::LayerNorm norm_{nullptr};
};
TORCH_MODULE(HistoryTransformer);

}  // namespace chimera::models
