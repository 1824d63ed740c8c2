#include "models/student_model.h"

namespace chimera::models {

StudentModelImpl::StudentModelImpl(const StudentModelOptions& o) : options(o) {
  TORCH_CHECK(o.memory.obs_dim == o.obs.out_dim(), "StudentModel: memory.obs_dim (", o.memory.obs_dim,
              ") must equal the observation token width (", o.obs.out_dim(), ")");
  TORCH_CHECK(o.decoder.memory_dim == o.memory.dim, "StudentModel: decoder.memory_dim (", o.decoder.memory_dim,
              ") must equal memory.dim (", o.memory.dim, ")");
  obs_encoder_ = register_module("obs_encoder", ObservationEncoder(o.obs));
  memory_ = register_module("memory", Kinaema(o.memory));
  decoder_ = register_module("decoder", PoseDecoder(o.decoder));
}

}  // namespace chimera::models
