#include "models/memories/lru_memory.h"

#include <cmath>

#include "models/init.h"

namespace chimera::models {

StudentMemoryShape LruMemoryImpl::shape_of(const StudentMemoryOptions& o) {
  StudentMemoryShape s;
  s.state = {2 * o.lru.state};
  s.values = 2 * o.lru.state;
  s.tokens = 1;
  s.token_dim = mapped_token_dim(o.lru.readout, o.token_dim);
  return s;
}

LruMemoryImpl::LruMemoryImpl(const StudentMemoryOptions& o) : options(o) {
  const auto& l = o.lru;
  TORCH_CHECK(o.obs_dim > 0 && l.state > 0 && l.readout > 0 && o.token_dim > 0,
              "LruMemory: obs_dim, lru.state, lru.readout, token_dim must be > 0");
  TORCH_CHECK(l.r_min >= 0.0 && l.r_min < l.r_max && l.r_max < 1.0, "LruMemory: need 0 <= r_min < r_max < 1, got ",
              l.r_min, ", ", l.r_max);
  TORCH_CHECK(l.max_phase > 0.0, "LruMemory: max_phase must be > 0, got ", l.max_phase);
  const int64_t n = l.state;
  torch::Tensor nu, theta, gamma;
  {
    torch::NoGradGuard no_grad;
    // |λ|^2 = u1 (r_max^2 - r_min^2) + r_min^2, |λ| = exp(-exp(ν))  =>  ν = log(-log|λ|^2 / 2)
    const auto u1 = torch::rand({n}, torch::kFloat64);
    const auto u2 = torch::rand({n}, torch::kFloat64).clamp_min(1e-7);
    const auto r2 = u1 * (l.r_max * l.r_max - l.r_min * l.r_min) + l.r_min * l.r_min;
    nu = torch::log(-0.5 * torch::log(r2));
    theta = torch::log(l.max_phase * u2);
    gamma = torch::log(torch::sqrt(1.0 - r2));
  }
  nu_log_ = register_parameter("nu_log", nu.to(torch::kFloat32));
  theta_log_ = register_parameter("theta_log", theta.to(torch::kFloat32));
  gamma_log_ = register_parameter("gamma_log", gamma.to(torch::kFloat32));
  b_ = register_parameter("B", torch::randn({2 * n, o.obs_dim}) / std::sqrt(2.0 * static_cast<double>(o.obs_dim)));
  c_ = register_parameter("C", torch::randn({l.readout, 2 * n}) / std::sqrt(static_cast<double>(n)));
  if (l.readout % o.token_dim != 0) to_tokens_ = register_module("to_tokens", make_linear(l.readout, o.token_dim));
  shape_ = shape_of(o);
}

torch::Tensor LruMemoryImpl::lambda_modulus() const { return torch::exp(-torch::exp(nu_log_)); }
torch::Tensor LruMemoryImpl::lambda_real() const { return lambda_modulus() * torch::cos(torch::exp(theta_log_)); }
torch::Tensor LruMemoryImpl::lambda_imag() const { return lambda_modulus() * torch::sin(torch::exp(theta_log_)); }

torch::Tensor LruMemoryImpl::init_memory(int64_t batch) const {
  TORCH_CHECK(batch > 0, "LruMemory::init_memory: batch must be > 0, got ", batch);
  return torch::zeros({batch, 2 * options.lru.state}, nu_log_.options());
}

torch::Tensor LruMemoryImpl::update(const torch::Tensor& memory, const torch::Tensor& obs_token) {
  const int64_t b = check_memory(memory, "LruMemory::update");
  check_obs(obs_token, b, options.obs_dim, "LruMemory::update");
  const int64_t n = options.lru.state;
  // The recurrence itself runs in the memory's dtype (float32 state, even under autocast).
  const auto dtype = memory.scalar_type();
  const auto lr = lambda_real().to(dtype), li = lambda_imag().to(dtype);
  const auto gamma = torch::exp(gamma_log_).to(dtype).repeat({2});                 // (2N)
  const auto bu = torch::nn::functional::linear(obs_token, b_).to(dtype) * gamma;  // (B, 2N)
  const auto xr = memory.narrow(1, 0, n), xi = memory.narrow(1, n, n);             // (B, N) each
  auto next_r = lr * xr - li * xi + bu.narrow(1, 0, n);
  auto next_i = lr * xi + li * xr + bu.narrow(1, n, n);
  return torch::cat({next_r, next_i}, 1);
}

torch::Tensor LruMemoryImpl::memory_tokens(const torch::Tensor& memory) {
  check_memory(memory, "LruMemory::memory_tokens");
  auto y = torch::nn::functional::linear(memory, c_).unsqueeze(1);  // (B, 1, readout) = Re(C x)
  return to_tokens_ ? to_tokens_(y) : y;
}

}  // namespace chimera::models
