#include "models/history_transformer.h"

#include <c10/core/impl/LocalDispatchKeySet.h>

#include "models/init.h"
#include "models/pose.h"
#include "models/timestep_embedding.h"

namespace chimera::models {

HistoryTransformerImpl::HistoryTransformerImpl(const HistoryTransformerOptions& o) : options(o) {
  TORCH_CHECK(o.obs_dim > 0 && o.dim > 0 && o.layers > 0, "HistoryTransformer: obs_dim, dim, layers must be > 0");
  TORCH_CHECK(o.heads > 0 && o.dim % o.heads == 0, "HistoryTransformer: heads (", o.heads, ") must divide dim (",
              o.dim, ")");
  TORCH_CHECK(o.dim % 2 == 0, "HistoryTransformer: dim must be even (sinusoidal embedding), got ", o.dim);
  TORCH_CHECK(!o.bottleneck || o.tokens > 0, "HistoryTransformer: tokens must be > 0 with a bottleneck");
  TORCH_CHECK(!o.pose_embedding || o.obs_dim > kFramePoseChannels,
              "HistoryTransformer: pose_embedding needs obs_dim > ", kFramePoseChannels);
  const int64_t features = o.obs_dim - (o.pose_embedding ? kFramePoseChannels : 0);
  input_proj_ = register_module("input_proj", make_linear(features, o.dim));
  if (o.pose_embedding)
    pose_embed_ = register_module("pose_embed", Mlp(MlpOptions{kFramePoseChannels, o.dim, o.dim}));
  if (o.bottleneck) {
    bottleneck_tokens_ = register_parameter("bottleneck_tokens", torch::zeros({o.tokens, o.dim}));
    trunc_normal_(bottleneck_tokens_);
  }
  blocks_ = register_module("blocks", torch::nn::ModuleList());
  for (int64_t i = 0; i < o.layers; ++i) {
    blocks_->push_back(TransformerBlock(TransformerBlockOptions{o.dim, o.heads, o.mlp_ratio, 0.0, 1e-6}));
  }
  norm_ = register_module("norm", make_layer_norm(o.dim));
}

torch::Tensor HistoryTransformerImpl::timestep_index(int64_t batch, int64_t frames, const torch::Tensor& lengths,
                                                     int64_t first_step, torch::Device device) const {
  auto steps = torch::arange(first_step, first_step + frames, torch::TensorOptions().dtype(torch::kLong).device(device));
  if (!options.timestep_age) return steps.unsqueeze(0);
  // The newest frame of sample b is at first_step + len_b - 1: its age is 0.
  auto newest = lengths.defined() ? lengths.to(device, torch::kLong) + (first_step - 1)
                                  : torch::full({batch}, first_step + frames - 1, steps.options());
  return (newest.unsqueeze(1) - steps.unsqueeze(0)).clamp_min(0);  // padded frames (negative age) -> 0
}

torch::Tensor poses_relative_to_newest(const torch::Tensor& poses, const torch::Tensor& lengths) {
  const c10::impl::ExcludeDispatchKeyGuard no_autocast(c10::autocast_dispatch_keyset);  // pose math in float32
  const auto p = poses.to(torch::kFloat32);
  const int64_t b = p.size(0), t = p.size(1);
  const auto last = lengths.defined() ? lengths.to(p.device(), torch::kLong) - 1
                                      : torch::full({b}, t - 1, torch::TensorOptions().dtype(torch::kLong).device(p.device()));
  const auto newest = p.gather(1, last.view({b, 1, 1}).expand({b, 1, kFramePoseChannels}));  // (B, 1, 7)
  return pose_relative(newest.expand_as(p), p);
}

HistoryTransformerOutput HistoryTransformerImpl::forward(const torch::Tensor& obs, const torch::Tensor& lengths,
                                                         int64_t first_step, const torch::Tensor& step_offsets) {
  TORCH_CHECK(obs.dim() == 3 && obs.size(2) == options.obs_dim, "HistoryTransformer: obs must be (B, T, ",
              options.obs_dim, "), got ", obs.sizes());
  const int64_t b = obs.size(0), t = obs.size(1), e = options.dim;
  TORCH_CHECK(t > 0, "HistoryTransformer: empty sequence");
  const auto dev = obs.device();
  if (lengths.defined())
    TORCH_CHECK(lengths.dim() == 1 && lengths.size(0) == b, "HistoryTransformer: lengths must be (B=", b, "), got ",
                lengths.sizes());
  auto index = timestep_index(b, t, lengths, first_step, dev);  // (B or 1, T)
  if (step_offsets.defined()) {
    TORCH_CHECK(step_offsets.dim() == 1 && step_offsets.size(0) == b, "HistoryTransformer: step_offsets must be (B=",
                b, "), got ", step_offsets.sizes());
    index = index + step_offsets.to(dev, torch::kLong).unsqueeze(1);
  }
  const int64_t features = options.obs_dim - (options.pose_embedding ? kFramePoseChannels : 0);
  auto x = input_proj_(obs.narrow(2, 0, features)) +
           sinusoidal_embedding(index, e, options.timestep_base).to(obs.dtype());  // (B, T, E)
  if (options.pose_embedding) {
    const auto poses = obs.narrow(2, features, kFramePoseChannels);  // (B, T, 7) in the first frame
    x = x + pose_embed_(poses_relative_to_newest(poses, lengths)).to(x.dtype());
  }

  torch::Tensor frame_valid;  // (B, T)
  if (lengths.defined()) {
    auto len = lengths.to(dev, torch::kLong);
    frame_valid = torch::arange(t, len.options()).unsqueeze(0) < len.unsqueeze(1);
  } else {
    frame_valid = torch::ones({b, t}, torch::TensorOptions().dtype(torch::kBool).device(dev));
  }

  const int64_t s = options.bottleneck ? options.tokens : 0;
  if (s > 0) x = torch::cat({x, bottleneck_tokens_.unsqueeze(0).expand({b, s, e}).to(x.dtype())}, 1);
  const int64_t l = t + s;

  AttentionMask mask;
  auto bool_opts = torch::TensorOptions().dtype(torch::kBool).device(dev);
  mask.key_valid = s > 0 ? torch::cat({frame_valid, torch::ones({b, s}, bool_opts)}, 1) : frame_valid;
  if (options.causal) {
    if (s == 0) {
      mask.causal = true;
    } else {
      // Frames: causal among frames, never see bottleneck tokens. Bottleneck rows: everything.
      auto allowed = torch::ones({l, l}, bool_opts);
      allowed.narrow(0, 0, t).copy_(torch::cat({torch::ones({t, t}, bool_opts).tril(), torch::zeros({t, s}, bool_opts)}, 1));
      mask.allowed = allowed.unsqueeze(0);
    }
  } else if (!lengths.defined()) {
    mask.key_valid = torch::Tensor();  // nothing to mask: lets SDPA pick the flash kernel
  }
  for (const auto& block : *blocks_) x = block->as<TransformerBlock>()->forward(x, mask);
  x = norm_(x);

  HistoryTransformerOutput out;
  out.frames = x.narrow(1, 0, t);
  out.frame_valid = frame_valid;
  if (s > 0) out.bottleneck = x.narrow(1, t, s);
  return out;
}

torch::Tensor HistoryTransformerImpl::bottleneck(const torch::Tensor& obs, const torch::Tensor& lengths) {
  TORCH_CHECK(options.bottleneck, "HistoryTransformer::bottleneck: this is a History Transformer without bottleneck");
  return forward(obs, lengths).bottleneck;
}

MemoryTokens HistoryTransformerImpl::memory(const torch::Tensor& obs, const torch::Tensor& lengths,
                                            const torch::Tensor& step_offsets) {
  auto out = forward(obs, lengths, 1, step_offsets);
  if (options.bottleneck) return MemoryTokens{out.bottleneck, {}};
  return MemoryTokens{out.frames, out.frame_valid};
}

}  // namespace chimera::models
