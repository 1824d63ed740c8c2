#include "models/student_model.h"

#include "models/init.h"
#include "models/memories/memory_factory.h"

namespace chimera::models {

StudentModelImpl::StudentModelImpl(const StudentModelOptions& o) : options(o) {
  TORCH_CHECK(o.memory.obs_dim == o.obs.out_dim(), "StudentModel: memory.obs_dim (", o.memory.obs_dim,
              ") must equal the observation token width (", o.obs.out_dim(), ")");
  // What the memory needs to know about its neighbours comes from them.
  options.memory.token_dim = o.decoder.dim;
  options.memory.obs_patches = o.obs.vit.num_patches();
  options.memory.obs_patch_dim = o.obs.patch_proj_dim;
  options.memory.obs_odom_dim = o.obs.odom_dim;
  const StudentMemoryShape shape = student_memory_shape(options.memory);
  TORCH_CHECK(o.decoder.memory_dim == shape.token_dim, "StudentModel: decoder.memory_dim (", o.decoder.memory_dim,
              ") must equal the width of the ", o.memory.kind, " memory's tokens (", shape.token_dim, ")");
  TORCH_CHECK(o.distill_dim >= 0, "StudentModel: distill_dim must be >= 0, got ", o.distill_dim);
  obs_encoder_ = register_module("obs_encoder", ObservationEncoder(o.obs));
  memory_ = register_module("memory", make_student_memory(options.memory));
  decoder_ = register_module("decoder", PoseDecoder(o.decoder));
  if (o.distill_dim > 0 && shape.slots > 0 && (shape.slot_dim != o.distill_dim || o.distill_map_always)) {
    distill_map_ = register_module("distill_map", make_linear(shape.slot_dim, o.distill_dim));
  }
}

torch::Tensor StudentModelImpl::update(const torch::Tensor& memory, const torch::Tensor& obs_token) {
  if (!checkpoint_update_) return memory_->update(memory, obs_token);
  // One node per step: the rollout keeps M_{t-1} (and a view of õ_t) per step instead of every
  // intermediate of the update (Kinaema, paper sizes, batch 32, bf16: ~4 MB instead of ~300 MB
  // per step); backward recomputes one step at a time (+1 update forward). Coarser nodes (k
  // steps each) would keep k x fewer states but hold k steps' activations during backward, and
  // the states are already small.
  return checkpoint1([this](const std::vector<torch::Tensor>& x) { return memory_->update(x[0], x[1]); },
                     {memory, obs_token}, memory_->parameters());
}

torch::Tensor StudentModelImpl::update_prepared(const torch::Tensor& memory, const torch::Tensor& prepared) {
  if (!checkpoint_update_) return memory_->update_prepared(memory, prepared);
  return checkpoint1([this](const std::vector<torch::Tensor>& x) { return memory_->update_prepared(x[0], x[1]); },
                     {memory, prepared}, memory_->parameters());
}

void StudentModelImpl::set_activation_checkpointing(const ActivationCheckpointing& setting) {
  const int64_t chunk = setting.encoder ? setting.encoder_chunk : 0;
  obs_encoder_->vit_->set_activation_checkpointing(chunk);
  decoder_->goal_encoder_->set_activation_checkpointing(chunk);
  checkpoint_update_ = setting.sequence;
}

bool StudentModelImpl::distillable(int64_t teacher_tokens) const {
  return memory_->shape().slots > 0 && memory_->shape().slots == teacher_tokens;
}

torch::Tensor StudentModelImpl::distill_memory(const torch::Tensor& memory) {
  auto slots = memory_->slot_view(memory);
  TORCH_CHECK(slots.defined(), "StudentModel::distill_memory: the ", options.memory.kind,
              " memory is a flat state without slots; it cannot be distilled");
  return distill_map_ ? distill_map_(slots) : slots;
}

}  // namespace chimera::models
