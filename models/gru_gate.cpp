#include "models/gru_gate.h"

namespace chimera::models {

GruGateImpl::GruGateImpl(const GruGateOptions& o) : options(o) {
  TORCH_CHECK(o.dim > 0 && o.layers > 0, "GruGate: dim and layers must be > 0, got ", o.dim, ", ", o.layers);
  cells_ = register_module("cells", torch::nn::ModuleList());
  for (int64_t k = 0; k < o.layers; ++k) cells_->push_back(torch::nn::GRUCell(o.dim, o.dim));
}

torch::Tensor GruGateImpl::forward(const torch::Tensor& input, const torch::Tensor& hidden) {
  TORCH_CHECK(input.dim() == 2 && input.sizes() == hidden.sizes() && input.size(1) == options.dim,
              "GruGate: input and hidden must both be (N, ", options.dim, "), got ", input.sizes(), " and ",
              hidden.sizes());
  if (!torch::GradMode::is_enabled() && hidden_fused()) return forward_fused(input, hidden);
  return forward_cells(input, hidden);
}

torch::Tensor GruGateImpl::forward_cells(const torch::Tensor& input, const torch::Tensor& hidden) {
  torch::Tensor x = input;
  for (size_t k = 0; k < cells_->size(); ++k) x = cell(k).forward(x, hidden);
  return x;
}

void GruGateImpl::fuse_hidden_weights() {
  torch::NoGradGuard no_grad;
  std::vector<torch::Tensor> w, b;
  for (size_t k = 0; k < cells_->size(); ++k) {
    w.push_back(cell(k).weight_hh);
    b.push_back(cell(k).bias_hh);
  }
  w_hh_ = torch::stack(w);  // (L, 3E, E), a copy in the parameters' device/dtype
  b_hh_ = torch::stack(b);  // (L, 3E)
  for (size_t k = 0; k < cells_->size(); ++k) {
    const auto i = static_cast<int64_t>(k);
    cell(k).weight_hh.set_data(w_hh_[i]);
    cell(k).bias_hh.set_data(b_hh_[i]);
  }
}

bool GruGateImpl::hidden_fused() const {
  if (!w_hh_.defined()) return false;
  const int64_t e = options.dim;
  const auto* w0 = static_cast<const char*>(w_hh_.data_ptr());
  const auto* b0 = static_cast<const char*>(b_hh_.data_ptr());
  for (size_t k = 0; k < cells_->size(); ++k) {
    const auto& c = cells_->at<torch::nn::GRUCellImpl>(k);
    const auto i = static_cast<int64_t>(k);
    // Same storage at the k-th slice, same dtype (a cast by to() allocates new storage).
    if (c.weight_hh.scalar_type() != w_hh_.scalar_type() || c.bias_hh.scalar_type() != b_hh_.scalar_type() ||
        c.weight_hh.data_ptr() != w0 + i * 3 * e * e * w_hh_.element_size() ||
        c.bias_hh.data_ptr() != b0 + i * 3 * e * b_hh_.element_size())
      return false;
  }
  return true;
}

// The cells of forward_cells with the hidden products in one bmm: the hidden state broadcast
// over the L cells (stride 0, no copy) times the stacked weights -> (L, N, 3E), each cell's
// slice contiguous. Gate math as ATen's GRUCell: on CUDA its fused pointwise kernel (biases
// added there), elsewhere its CPU formula.
torch::Tensor GruGateImpl::forward_fused(const torch::Tensor& input, const torch::Tensor& hidden) {
  const int64_t l = static_cast<int64_t>(cells_->size()), n = input.size(0), e = options.dim;
  const auto hg_all = at::bmm(hidden.unsqueeze(0).expand({l, n, e}), w_hh_.transpose(1, 2));  // (L, N, 3E)
  torch::Tensor x = input;
  if (input.is_cuda()) {
    // Under autocast the matmuls give bf16 while hidden and the biases stay fp32: cast once.
    const auto dt = hg_all.scalar_type();
    const auto h = hidden.to(dt);
    for (int64_t k = 0; k < l; ++k) {
      auto& c = cell(static_cast<size_t>(k));
      const auto ig = at::matmul(x, c.weight_ih.t());  // (N, 3E), [r, z, n]
      x = std::get<0>(at::_thnn_fused_gru_cell(ig.to(dt), hg_all[k], h, c.bias_ih.to(dt), b_hh_[k].to(dt)));
    }
    return x;
  }
  for (int64_t k = 0; k < l; ++k) {
    auto& c = cell(static_cast<size_t>(k));
    const auto ig = torch::nn::functional::linear(x, c.weight_ih, c.bias_ih).chunk(3, 1);
    const auto hg = (hg_all[k] + b_hh_[k]).chunk(3, 1);
    const auto reset = (hg[0] + ig[0]).sigmoid_();
    const auto update = (hg[1] + ig[1]).sigmoid_();
    const auto cand = (ig[2] + hg[2] * reset).tanh_();
    x = (hidden - cand).mul_(update).add_(cand);
  }
  return x;
}

}  // namespace chimera::models
