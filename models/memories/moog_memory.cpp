#include "models/memories/moog_memory.h"

#include "models/init.h"
#include "models/transformer_block.h"

namespace chimera::models {

StudentMemoryShape MoogMemoryImpl::shape_of(const StudentMemoryOptions& o) {
  return slot_bank_shape(o.moog.tokens, o.moog.dim, o.token_dim);
}

MoogMemoryImpl::MoogMemoryImpl(const StudentMemoryOptions& o) : options(o) {
  const auto& g = o.moog;
  TORCH_CHECK(g.tokens > 0 && g.dim > 0 && g.layers > 0 && g.mlp_ratio > 0 && o.token_dim > 0,
              "MoogMemory: moog.tokens, moog.dim, moog.layers, moog.mlp_ratio, token_dim must be > 0");
  TORCH_CHECK(g.heads > 0 && g.dim % g.heads == 0, "MoogMemory: moog.heads (", g.heads, ") must divide moog.dim (",
              g.dim, ")");
  TORCH_CHECK(o.obs_patches > 0 && o.obs_patch_dim > 0 && o.obs_odom_dim > 0 &&
                  o.obs_patches * o.obs_patch_dim + o.obs_odom_dim == o.obs_dim,
              "MoogMemory: obs_dim (", o.obs_dim, ") must be obs_patches x obs_patch_dim + obs_odom_dim (",
              o.obs_patches, " x ", o.obs_patch_dim, " + ", o.obs_odom_dim, ")");
  // Unit-scale initial tokens: distinct from the start, so the corrector's queries (and the
  // decoder's keys) tell the tokens apart (at 0.02 they start as near-copies of each other).
  memory0_ = register_parameter("memory0", torch::zeros({g.tokens, g.dim}));
  trunc_normal_(memory0_, 1.0);
  blocks_ = register_module("blocks", torch::nn::ModuleList());
  for (int64_t i = 0; i < g.layers; ++i) {
    blocks_->push_back(TransformerBlock(TransformerBlockOptions{g.dim, g.heads, g.mlp_ratio, 0.0, 1e-6}));
  }
  patch_in_ = register_module("patch_in", make_linear(o.obs_patch_dim, g.dim));
  odom_in_ = register_module("odom_in", make_linear(o.obs_odom_dim, g.dim));
  obs_pos_ = register_parameter("obs_pos", torch::zeros({o.obs_patches + 1, g.dim}));
  trunc_normal_(obs_pos_);
  norm_query_ = register_module("norm_query", make_layer_norm(g.dim));
  norm_obs_ = register_module("norm_obs", make_layer_norm(g.dim));
  cross_attn_ = register_module("cross_attn", CrossAttention(CrossAttentionOptions{g.dim, g.dim, g.heads}));
  norm_mlp_ = register_module("norm_mlp", make_layer_norm(g.dim));
  const auto hidden = static_cast<int64_t>(static_cast<double>(g.dim) * g.mlp_ratio);
  mlp_ = register_module("mlp", Mlp(MlpOptions{g.dim, hidden, g.dim}));
  if (g.dim % o.token_dim != 0) to_tokens_ = register_module("to_tokens", make_linear(g.dim, o.token_dim));
  shape_ = shape_of(o);
}

torch::Tensor MoogMemoryImpl::init_memory(int64_t batch) const {
  TORCH_CHECK(batch > 0, "MoogMemory::init_memory: batch must be > 0, got ", batch);
  return memory0_.unsqueeze(0).expand({batch, options.moog.tokens, options.moog.dim});
}

torch::Tensor MoogMemoryImpl::observation_tokens(const torch::Tensor& obs_token) {
  const int64_t b = obs_token.size(0), p = options.obs_patches, pd = options.obs_patch_dim;
  const auto patches = patch_in_(obs_token.narrow(1, 0, p * pd).reshape({b, p, pd}));          // (B, P, E)
  const auto odom = odom_in_(obs_token.narrow(1, p * pd, options.obs_odom_dim)).unsqueeze(1);  // (B, 1, E)
  return torch::cat({patches, odom}, 1) + obs_pos_.to(patches.dtype());                        // (B, P + 1, E)
}

torch::Tensor MoogMemoryImpl::update(const torch::Tensor& memory, const torch::Tensor& obs_token) {
  const int64_t b = check_memory(memory, "MoogMemory::update");
  check_obs(obs_token, b, options.obs_dim, "MoogMemory::update");
  auto z = memory;
  for (const auto& block : *blocks_) z = block->as<TransformerBlock>()->forward(z);  // predict
  const auto obs = observation_tokens(obs_token);
  z = z + cross_attn_(norm_query_(z), norm_obs_(obs));  // correct: residual, no gate
  return z + mlp_(norm_mlp_(z));
}

torch::Tensor MoogMemoryImpl::memory_tokens(const torch::Tensor& memory) {
  check_memory(memory, "MoogMemory::memory_tokens");
  return to_tokens_ ? to_tokens_(memory) : memory;
}

}  // namespace chimera::models
