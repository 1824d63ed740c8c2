#include "models/mlp.h"

#include "models/init.h"

namespace chimera::models {

MlpImpl::MlpImpl(const MlpOptions& o) : options(o) {
  TORCH_CHECK(o.in > 0 && o.hidden > 0 && o.out > 0, "Mlp: in, hidden, out must be > 0, got ", o.in, ", ",
              o.hidden, ", ", o.out);
  fc1_ = register_module("fc1", make_linear(o.in, o.hidden));
  fc2_ = register_module("fc2", make_linear(o.hidden, o.out));
}

torch::Tensor MlpImpl::forward(const torch::Tensor& x) { return fc2_(torch::gelu(fc1_(x))); }

}  // namespace chimera::models
