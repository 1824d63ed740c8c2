#include "models/layer_scale.h"

namespace chimera::models {

LayerScaleImpl::LayerScaleImpl(const LayerScaleOptions& o) {
  TORCH_CHECK(o.dim > 0, "LayerScale: dim must be > 0, got ", o.dim);
  gamma_ = register_parameter("gamma", torch::full({o.dim}, o.init));
}

}  // namespace chimera::models
