#include "models/init.h"

namespace chimera::models {

void trunc_normal_(torch::Tensor t, double std) {
  torch::NoGradGuard no_grad;
  t.normal_(0.0, std).clamp_(-2.0 * std, 2.0 * std);
}

Linear make_linear(int64_t in, int64_t out, bool bias) {
  Linear linear(torch::nn::LinearOptions(in, out).bias(bias));
  {
    torch::NoGradGuard no_grad;
    torch::nn::init::xavier_uniform_(linear->weight);
  }
  if (bias) {
    torch::NoGradGuard no_grad;
    linear->bias.zero_();
  }
  return linear;
}

torch::nn::LayerNorm make_layer_norm(int64_t dim, double eps) {
  return torch::nn::LayerNorm(torch::nn::LayerNormOptions({dim}).eps(eps));
}

}  // namespace chimera::models
