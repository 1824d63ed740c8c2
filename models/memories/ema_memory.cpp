#include "models/memories/ema_memory.h"

#include "models/init.h"

namespace chimera::models {

StudentMemoryShape EmaMemoryImpl::shape_of(const StudentMemoryOptions& o) {
  return slot_bank_shape(o.ema.slots, o.ema.dim, o.token_dim);
}

EmaMemoryImpl::EmaMemoryImpl(const StudentMemoryOptions& o) : options(o) {
  const auto& e = o.ema;
  TORCH_CHECK(o.obs_dim > 0 && e.slots > 0 && e.dim > 0 && o.token_dim > 0,
              "EmaMemory: obs_dim, ema.slots, ema.dim, token_dim must be > 0");
  memory0_ = register_parameter("memory0", torch::zeros({e.slots, e.dim}));
  trunc_normal_(memory0_);
  // Time constants tau = 1 / (1 - a) log-spaced in [2, 1000]: logit(a) = log(tau - 1).
  const auto tau = torch::logspace(std::log10(2.0), 3.0, e.slots);
  decay_logit_ = register_parameter("decay_logit", torch::log(tau - 1.0));
  proj_ = register_module("proj", make_linear(o.obs_dim, e.slots * e.dim));
  if (e.dim % o.token_dim != 0) to_tokens_ = register_module("to_tokens", make_linear(e.dim, o.token_dim));
  shape_ = shape_of(o);
}

torch::Tensor EmaMemoryImpl::init_memory(int64_t batch) const {
  TORCH_CHECK(batch > 0, "EmaMemory::init_memory: batch must be > 0, got ", batch);
  return memory0_.unsqueeze(0).expand({batch, options.ema.slots, options.ema.dim});
}

torch::Tensor EmaMemoryImpl::update(const torch::Tensor& memory, const torch::Tensor& obs_token) {
  const int64_t b = check_memory(memory, "EmaMemory::update");
  check_obs(obs_token, b, options.obs_dim, "EmaMemory::update");
  const auto a = decay().view({1, options.ema.slots, 1});
  const auto x = proj_(obs_token).view({b, options.ema.slots, options.ema.dim});
  return a * memory + (1.0 - a) * x;
}

torch::Tensor EmaMemoryImpl::memory_tokens(const torch::Tensor& memory) {
  check_memory(memory, "EmaMemory::memory_tokens");
  return to_tokens_ ? to_tokens_(memory) : memory;
}

}  // namespace chimera::models
