#include "models/memories/gru_memory.h"

#include "models/init.h"

namespace chimera::models {

StudentMemoryShape GruMemoryImpl::shape_of(const StudentMemoryOptions& o) {
  StudentMemoryShape s;
  s.state = {o.gru.hidden};
  s.values = o.gru.hidden;
  s.tokens = 1;
  s.token_dim = mapped_token_dim(o.gru.hidden, o.token_dim);
  return s;
}

GruMemoryImpl::GruMemoryImpl(const StudentMemoryOptions& o) : options(o) {
  TORCH_CHECK(o.obs_dim > 0 && o.gru.hidden > 0 && o.token_dim > 0,
              "GruMemory: obs_dim, gru.hidden, token_dim must be > 0");
  h0_ = register_parameter("h0", torch::zeros({o.gru.hidden}));
  trunc_normal_(h0_);
  cell_ = register_module("cell", torch::nn::GRUCell(o.obs_dim, o.gru.hidden));
  if (o.gru.hidden % o.token_dim != 0)
    to_tokens_ = register_module("to_tokens", make_linear(o.gru.hidden, o.token_dim));
  shape_ = shape_of(o);
}

torch::Tensor GruMemoryImpl::init_memory(int64_t batch) const {
  TORCH_CHECK(batch > 0, "GruMemory::init_memory: batch must be > 0, got ", batch);
  return h0_.unsqueeze(0).expand({batch, options.gru.hidden});
}

torch::Tensor GruMemoryImpl::update(const torch::Tensor& memory, const torch::Tensor& obs_token) {
  const int64_t b = check_memory(memory, "GruMemory::update");
  check_obs(obs_token, b, options.obs_dim, "GruMemory::update");
  // GRUCell needs matching dtypes (autocast does not cover it on every device).
  return cell_(obs_token.to(memory.scalar_type()), memory);
}

torch::Tensor GruMemoryImpl::memory_tokens(const torch::Tensor& memory) {
  check_memory(memory, "GruMemory::memory_tokens");
  auto x = memory.unsqueeze(1);  // (B, 1, H)
  return to_tokens_ ? to_tokens_(x) : x;
}

}  // namespace chimera::models
