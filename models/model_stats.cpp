#include "models/model_stats.h"

namespace chimera::models {

int64_t count_parameters(const torch::nn::Module& module, bool trainable_only) {
  int64_t n = 0;
  for (const auto& p : module.parameters(/*recurse=*/true)) {
    if (!trainable_only || p.requires_grad()) n += p.numel();
  }
  return n;
}

std::vector<ParameterCount> parameter_breakdown(const torch::nn::Module& module) {
  std::vector<ParameterCount> out;
  int64_t own = 0;
  for (const auto& p : module.parameters(/*recurse=*/false)) own += p.numel();
  for (const auto& child : module.named_children()) {
    out.push_back({child.key(), count_parameters(*child.value())});
  }
  if (own > 0) out.push_back({"(own)", own});
  return out;
}

namespace {
double d(int64_t v) { return static_cast<double>(v); }
double linear(int64_t tokens, int64_t in, int64_t out) { return 2.0 * d(tokens) * d(in) * d(out); }
double attn_core(int64_t lq, int64_t lk, int64_t dim) { return 4.0 * d(lq) * d(lk) * d(dim); }  // QK^T + AV
}  // namespace

double transformer_block_flops(int64_t dim, int64_t tokens, double mlp_ratio) {
  const auto hidden = static_cast<int64_t>(d(dim) * mlp_ratio);
  return linear(tokens, dim, 3 * dim) + attn_core(tokens, tokens, dim) + linear(tokens, dim, dim) +
         linear(tokens, dim, hidden) + linear(tokens, hidden, dim);
}

double vit_flops(const ViTOptions& o) {
  const int64_t p = o.num_patches();
  return linear(p, 3 * o.patch_size * o.patch_size, o.embed_dim) +
         d(o.depth) * transformer_block_flops(o.embed_dim, 1 + p, o.mlp_ratio);
}

double observation_encoder_flops(const ObservationEncoderOptions& o) {
  return vit_flops(o.vit) + linear(o.vit.num_patches(), o.vit.embed_dim, o.patch_proj_dim) +
         linear(1, o.odom_in, o.odom_dim) + linear(1, o.odom_dim, o.odom_dim);
}

double kinaema_update_flops(const KinaemaOptions& o) {
  const double correction = linear(o.slots, o.dim, o.dim) + linear(1, o.obs_dim, o.dim);
  const double blocks = d(o.layers) * transformer_block_flops(o.dim, o.slots, o.mlp_ratio);
  const double gate = d(o.gru_layers) * (linear(o.slots, o.dim, 3 * o.dim) * 2.0);  // W_ih x + W_hh h
  return correction + blocks + gate;
}

double student_memory_update_flops(const StudentMemoryOptions& o) {
  if (o.kind == "gru") return linear(1, o.obs_dim, 3 * o.gru.hidden) + linear(1, o.gru.hidden, 3 * o.gru.hidden);
  if (o.kind == "lru") return linear(1, o.obs_dim, 2 * o.lru.state);
  if (o.kind == "xlstm") {
    const int64_t h = o.xlstm.heads, hd = o.xlstm.head_dim;
    return linear(1, o.obs_dim, 2 * h * hd + 2 * h) + 2.0 * d(h) * d(hd) * d(hd);  // projections + f'C + i' v k^T
  }
  if (o.kind == "moog") {
    const auto& g = o.moog;
    const int64_t obs_tokens = o.obs_patches + 1;
    const auto hidden = static_cast<int64_t>(d(g.dim) * g.mlp_ratio);
    const double predict = d(g.layers) * transformer_block_flops(g.dim, g.tokens, g.mlp_ratio);
    const double observe = linear(o.obs_patches, o.obs_patch_dim, g.dim) + linear(1, o.obs_odom_dim, g.dim);
    const double correct = linear(g.tokens, g.dim, g.dim) + linear(obs_tokens, g.dim, 2 * g.dim) +
                           attn_core(g.tokens, obs_tokens, g.dim) + linear(g.tokens, g.dim, g.dim) +
                           linear(g.tokens, g.dim, hidden) + linear(g.tokens, hidden, g.dim);
    return predict + observe + correct;
  }
  if (o.kind == "ema") return linear(1, o.obs_dim, o.ema.slots * o.ema.dim);
  return kinaema_update_flops(o);
}

double student_memory_readout_flops(const StudentMemoryOptions& o) {
  auto to_tokens = [&](int64_t tokens, int64_t e) {
    return e % o.token_dim == 0 ? 0.0 : linear(tokens, e, o.token_dim);
  };
  if (o.kind == "gru") return to_tokens(1, o.gru.hidden);
  if (o.kind == "lru") return linear(1, 2 * o.lru.state, o.lru.readout) + to_tokens(1, o.lru.readout);
  if (o.kind == "xlstm") {
    const int64_t h = o.xlstm.heads, r = o.xlstm.readout_queries, hd = o.xlstm.head_dim;
    return 2.0 * d(h) * d(r) * d(hd) * (d(hd) + 1.0) + to_tokens(h * r, hd);  // C q and n^T q
  }
  if (o.kind == "moog") return to_tokens(o.moog.tokens, o.moog.dim);
  if (o.kind == "ema") return to_tokens(o.ema.slots, o.ema.dim);
  return 0.0;
}

double history_transformer_flops(const HistoryTransformerOptions& o, int64_t frames) {
  const int64_t tokens = frames + (o.bottleneck ? o.tokens : 0);
  const double pose = o.pose_embedding ? linear(frames, kFramePoseChannels, o.dim) + linear(frames, o.dim, o.dim) : 0.0;
  return linear(frames, o.obs_dim - (o.pose_embedding ? kFramePoseChannels : 0), o.dim) + pose +
         d(o.layers) * transformer_block_flops(o.dim, tokens, o.mlp_ratio);
}

double pose_decoder_query_flops(const PoseDecoderOptions& o, int64_t memory_tokens) {
  const int64_t p = o.goal_encoder.num_patches(), dm = o.dim;
  const int64_t keys = memory_tokens * (o.memory_dim / dm);
  return vit_flops(o.goal_encoder) + linear(p, dm, dm) + attn_core(p, keys, dm) + linear(p, dm, dm) +
         d(o.blocks) * transformer_block_flops(dm, 1 + p, o.mlp_ratio) + linear(1, dm, o.head_hidden) +
         linear(1, o.head_hidden, o.out_dim);
}

double pose_decoder_flops(const PoseDecoderOptions& o, int64_t memory_tokens, int64_t queries) {
  const int64_t keys = memory_tokens * (o.memory_dim / o.dim);
  return linear(keys, o.dim, 2 * o.dim) + d(queries) * pose_decoder_query_flops(o, memory_tokens);
}

double mim_head_flops(const MimHeadOptions& o, int64_t patches, int64_t memory_tokens, int64_t queries) {
  const int64_t dm = o.dim, keys = memory_tokens * (o.memory_dim / dm);
  const double per_query = linear(patches, dm, dm) + attn_core(patches, keys, dm) + linear(patches, dm, dm) +
                           d(o.blocks) * transformer_block_flops(dm, patches, o.mlp_ratio) +
                           linear(patches, dm, o.patch_size * o.patch_size * o.channels);
  return linear(keys, dm, 2 * dm) + d(queries) * per_query;
}

}  // namespace chimera::models
