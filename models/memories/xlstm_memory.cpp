#include "models/memories/xlstm_memory.h"

#include <cmath>

#include "models/init.h"

namespace chimera::models {

StudentMemoryShape XlstmMemoryImpl::shape_of(const StudentMemoryOptions& o) {
  const int64_t h = o.xlstm.heads, d = o.xlstm.head_dim;
  StudentMemoryShape s;
  s.values = h * d * d + h * d + h;
  s.state = {s.values};
  s.tokens = h * o.xlstm.readout_queries;
  s.token_dim = mapped_token_dim(d, o.token_dim);
  return s;
}

XlstmMemoryImpl::XlstmMemoryImpl(const StudentMemoryOptions& o) : options(o) {
  const auto& x = o.xlstm;
  TORCH_CHECK(o.obs_dim > 0 && x.heads > 0 && x.head_dim > 0 && x.readout_queries > 0 && o.token_dim > 0,
              "XlstmMemory: obs_dim, xlstm.heads, xlstm.head_dim, xlstm.readout_queries, token_dim must be > 0");
  const int64_t h = x.heads, d = x.head_dim;
  norm_ = register_module("norm", make_layer_norm(o.obs_dim));
  kv_ = register_module("kv", make_linear(o.obs_dim, 2 * h * d));
  igate_ = register_module("igate", make_linear(o.obs_dim, h));
  fgate_ = register_module("fgate", make_linear(o.obs_dim, h));
  {
    // As the reference mLSTM: gates start input-independent, forget biases spread over
    // [3, 6] (long memories from the start), input biases ~ N(0, 0.1).
    torch::NoGradGuard no_grad;
    igate_->weight.zero_();
    fgate_->weight.zero_();
    igate_->bias.normal_(0.0, 0.1);
    fgate_->bias.copy_(torch::linspace(3.0, 6.0, h));
  }
  queries_ = register_parameter("queries", torch::zeros({h, x.readout_queries, d}));
  {
    torch::NoGradGuard no_grad;
    queries_.normal_(0.0, 1.0 / std::sqrt(static_cast<double>(d)));
  }
  out_norm_ = register_module("out_norm", make_layer_norm(d));
  if (d % o.token_dim != 0) to_tokens_ = register_module("to_tokens", make_linear(d, o.token_dim));
  shape_ = shape_of(o);
}

torch::Tensor XlstmMemoryImpl::init_memory(int64_t batch) const {
  TORCH_CHECK(batch > 0, "XlstmMemory::init_memory: batch must be > 0, got ", batch);
  return torch::zeros({batch, shape_.values}, queries_.options());
}

XlstmState XlstmMemoryImpl::unpack(const torch::Tensor& memory) const {
  const int64_t b = check_memory(memory, "XlstmMemory");
  const int64_t h = options.xlstm.heads, d = options.xlstm.head_dim;
  XlstmState s;
  s.c = memory.narrow(1, 0, h * d * d).view({b, h, d, d});
  s.n = memory.narrow(1, h * d * d, h * d).view({b, h, d});
  s.m = memory.narrow(1, h * d * d + h * d, h);
  return s;
}

torch::Tensor XlstmMemoryImpl::pack(const XlstmState& s) const {
  return torch::cat({s.c.flatten(1), s.n.flatten(1), s.m.flatten(1)}, 1);
}

XlstmInputs XlstmMemoryImpl::inputs(const torch::Tensor& obs_token) {
  const int64_t b = obs_token.size(0), h = options.xlstm.heads, d = options.xlstm.head_dim;
  const auto u = norm_(obs_token);
  const auto kv = kv_(u).view({b, 2, h, d});
  XlstmInputs in;
  in.k = kv.select(1, 0) / std::sqrt(static_cast<double>(d));
  in.v = kv.select(1, 1);
  in.i_pre = igate_(u);
  in.f_pre = fgate_(u);
  return in;
}

torch::Tensor XlstmMemoryImpl::update(const torch::Tensor& memory, const torch::Tensor& obs_token) {
  const int64_t b = check_memory(memory, "XlstmMemory::update");
  check_obs(obs_token, b, options.obs_dim, "XlstmMemory::update");
  const auto dtype = memory.scalar_type();  // the state stays in its own dtype (float32 under autocast)
  const XlstmState prev = unpack(memory);
  const XlstmInputs in = inputs(obs_token);
  const auto k = in.k.to(dtype), v = in.v.to(dtype);
  const auto i_pre = in.i_pre.to(dtype), f_pre = in.f_pre.to(dtype);
  const auto log_f = options.xlstm.exp_forget() ? f_pre : torch::log_sigmoid(f_pre);  // (B, H)
  const auto m = torch::maximum(log_f + prev.m, i_pre);                             // (B, H)
  const auto i_s = torch::exp(i_pre - m), f_s = torch::exp(log_f + prev.m - m);     // (B, H), <= 1
  XlstmState next;
  next.c = f_s.unsqueeze(-1).unsqueeze(-1) * prev.c +
           i_s.unsqueeze(-1).unsqueeze(-1) * (v.unsqueeze(-1) * k.unsqueeze(-2));  // (B, H, d_v, d_k)
  next.n = f_s.unsqueeze(-1) * prev.n + i_s.unsqueeze(-1) * k;                     // (B, H, d_k)
  next.m = m;
  return pack(next);
}

torch::Tensor XlstmMemoryImpl::read(const torch::Tensor& memory) const {
  const XlstmState s = unpack(memory);
  const auto q = queries_.to(memory.scalar_type());                        // (H, R, d_k)
  const auto num = torch::matmul(s.c, q.transpose(1, 2)).transpose(2, 3);  // (B, H, R, d_v)
  const auto qn = torch::matmul(q, s.n.unsqueeze(-1)).squeeze(-1);         // (B, H, R)
  // max(|n^T q|, exp(-m)); the floor keeps 0/0 away if both underflow (never at sane scales).
  const auto den = torch::maximum(qn.abs(), torch::exp(-s.m).unsqueeze(-1)).clamp_min(1e-30);
  return num / den.unsqueeze(-1);
}

torch::Tensor XlstmMemoryImpl::memory_tokens(const torch::Tensor& memory) {
  const int64_t b = memory.size(0);
  auto h = out_norm_(read(memory));  // (B, H, R, d_v)
  h = h.reshape({b, options.xlstm.heads * options.xlstm.readout_queries, options.xlstm.head_dim});
  return to_tokens_ ? to_tokens_(h) : h;
}

}  // namespace chimera::models
