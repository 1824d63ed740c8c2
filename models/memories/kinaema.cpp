#include "models/memories/kinaema.h"

#include "models/init.h"

namespace chimera::models {

StudentMemoryShape KinaemaImpl::shape_of(const KinaemaOptions& o) {
  return slot_bank_shape(o.slots, o.dim, /*token_dim=*/o.dim);  // tokens as they are
}

KinaemaImpl::KinaemaImpl(const KinaemaOptions& o) : options(o) {
  TORCH_CHECK(o.obs_dim > 0 && o.slots > 0 && o.dim > 0 && o.layers > 0 && o.gru_layers > 0,
              "Kinaema: obs_dim, slots, dim, layers, gru_layers must be > 0");
  TORCH_CHECK(o.heads > 0 && o.dim % o.heads == 0, "Kinaema: heads (", o.heads, ") must divide dim (", o.dim, ")");
  memory0_ = register_parameter("memory0", torch::zeros({o.slots, o.dim}));
  slot_embed_ = register_parameter("slot_embed", torch::zeros({o.slots, o.dim}));
  trunc_normal_(memory0_);
  trunc_normal_(slot_embed_);
  correction_ = register_module("correction", make_linear(o.dim + o.obs_dim, o.dim));
  blocks_ = register_module("blocks", torch::nn::ModuleList());
  for (int64_t i = 0; i < o.layers; ++i) {
    blocks_->push_back(TransformerBlock(TransformerBlockOptions{o.dim, o.heads, o.mlp_ratio, 0.0, 1e-6}));
  }
  norm_ = register_module("norm", make_layer_norm(o.dim));
  gate_ = register_module("gate", GruGate(GruGateOptions{o.dim, o.gru_layers}));
  shape_ = shape_of(o);
}

torch::Tensor KinaemaImpl::init_memory(int64_t batch) const {
  TORCH_CHECK(batch > 0, "Kinaema::init_memory: batch must be > 0, got ", batch);
  return memory0_.unsqueeze(0).expand({batch, options.slots, options.dim});
}

torch::Tensor KinaemaImpl::update(const torch::Tensor& memory, const torch::Tensor& obs_token) {
  TORCH_CHECK(obs_token.dim() == 2 && obs_token.size(0) == memory.size(0) && obs_token.size(1) == options.obs_dim,
              "Kinaema::update: obs_token must be (B=", memory.size(0), ", ", options.obs_dim, "), got ",
              obs_token.sizes());
  return update_projected(memory, project_observations(obs_token));
}

torch::Tensor KinaemaImpl::project_observations(const torch::Tensor& obs_token) {
  TORCH_CHECK(obs_token.dim() >= 1 && obs_token.size(-1) == options.obs_dim,
              "Kinaema::project_observations: obs_token must be (..., ", options.obs_dim, "), got ", obs_token.sizes());
  const auto& w = correction_->weight;  // (E, E + obs_dim)
  return torch::nn::functional::linear(obs_token, w.narrow(1, options.dim, options.obs_dim), correction_->bias);
}

torch::Tensor KinaemaImpl::update_projected(const torch::Tensor& memory, const torch::Tensor& obs_proj) {
  const int64_t s = options.slots, e = options.dim;
  TORCH_CHECK(memory.dim() == 3 && memory.size(1) == s && memory.size(2) == e, "Kinaema::update: memory must be (B, ",
              s, ", ", e, "), got ", memory.sizes());
  TORCH_CHECK(obs_proj.dim() == 2 && obs_proj.size(0) == memory.size(0) && obs_proj.size(1) == e,
              "Kinaema::update_projected: obs_proj must be (B=", memory.size(0), ", ", e, "), got ", obs_proj.sizes());
  const int64_t b = memory.size(0);
  // correction(cat([M + e, õ])) computed as W_m (M + e) + (W_o õ + bias): the õ half once per sample.
  const auto& w = correction_->weight;                                                        // (E, E + obs_dim)
  auto from_memory = torch::nn::functional::linear(memory + slot_embed_, w.narrow(1, 0, e));  // (B, S, E)
  auto x = from_memory + obs_proj.unsqueeze(1);                                               // (B, S, E)
  for (const auto& block : *blocks_) x = block->as<TransformerBlock>()->forward(x);
  x = norm_(x);
  auto out = gate_(x.reshape({b * s, e}), memory.reshape({b * s, e}));  // (B*S, E)
  return out.view({b, s, e});
}

}  // namespace chimera::models
