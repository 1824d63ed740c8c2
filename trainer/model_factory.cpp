#include "trainer/model_factory.h"

#include <stdexcept>

namespace chimera {

models::ViTOptions vit_options(const config::Config& c) {
  const auto& e = c.model.encoder;
  models::ViTOptions o;
  o.embed_dim = e.embed_dim;
  o.depth = e.depth;
  o.heads = e.heads;
  o.mlp_ratio = e.mlp_ratio;
  o.patch_size = e.patch_size;
  o.pos_grid = e.pos_grid;
  o.layerscale_init = e.layerscale_init;
  o.image_size = c.data.image_size;
  return o;
}

models::ObservationEncoderOptions observation_encoder_options(const config::Config& c) {
  models::ObservationEncoderOptions o;
  o.vit = vit_options(c);
  o.patch_proj_dim = c.model.encoder.patch_proj_dim;
  o.odom_dim = c.model.encoder.odom_dim;
  return o;
}

models::PoseDecoderOptions pose_decoder_options(const config::Config& c, int64_t memory_dim, bool mask_token) {
  const auto& d = c.model.decoder;
  models::PoseDecoderOptions o;
  o.goal_encoder = vit_options(c);
  o.goal_encoder.mask_token = mask_token;
  o.memory_dim = memory_dim;
  o.dim = d.dim;
  o.blocks = d.blocks;
  o.heads = d.heads;
  o.mlp_ratio = d.mlp_ratio;
  o.head_hidden = d.head_hidden;
  return o;
}

models::StudentModelOptions student_options(const config::Config& c) {
  const auto& s = c.model.student;
  models::StudentModelOptions o;
  o.obs = observation_encoder_options(c);
  o.memory.obs_dim = o.obs.out_dim();
  o.memory.slots = s.slots;
  o.memory.dim = s.dim;
  o.memory.layers = s.layers;
  o.memory.heads = s.heads;
  o.memory.mlp_ratio = s.mlp_ratio;
  o.memory.gru_layers = s.gru_layers;
  o.decoder = pose_decoder_options(c, s.dim, /*mask_token=*/false);
  return o;
}

models::TeacherModelOptions teacher_options(const config::Config& c) {
  const auto& t = c.model.teacher;
  const auto& d = c.model.decoder;
  models::TeacherModelOptions o;
  o.obs = observation_encoder_options(c);
  o.transformer.obs_dim = o.obs.out_dim();
  o.transformer.dim = t.dim;
  o.transformer.layers = t.layers;
  o.transformer.heads = t.heads;
  o.transformer.mlp_ratio = t.mlp_ratio;
  o.transformer.bottleneck = t.bottleneck;
  o.transformer.tokens = t.tokens;
  o.transformer.causal = t.causal;
  o.decoder = pose_decoder_options(c, t.dim, /*mask_token=*/true);
  o.mim.dim = d.dim;
  o.mim.memory_dim = t.dim;
  o.mim.heads = d.heads;
  o.mim.mlp_ratio = d.mlp_ratio;
  o.mim.blocks = d.mim_blocks;
  o.mim.patch_size = c.model.encoder.patch_size;
  o.mim_mask_ratio = d.mim_mask_ratio;
  return o;
}

namespace {
void prepare_vits(const config::Config& c, std::initializer_list<models::ViTImpl*> vits, bool load_weights) {
  const auto& e = c.model.encoder;
  for (auto* vit : vits) {
    if (load_weights && !e.weights.empty()) {
      try {
        vit->load_weights(e.weights);
      } catch (const std::runtime_error& err) {
        throw std::runtime_error(std::string("model.encoder.weights: ") + err.what());
      }
    }
    vit->set_frozen(e.freeze);
  }
}
}  // namespace

models::StudentModel make_student(const config::Config& c, bool load_weights) {
  models::StudentModel m(student_options(c));
  prepare_vits(c, {m->obs_encoder_->vit_.get(), m->decoder_->goal_encoder_.get()}, load_weights);
  return m;
}

models::TeacherModel make_teacher(const config::Config& c, bool load_weights) {
  models::TeacherModel m(teacher_options(c));
  prepare_vits(c, {m->obs_encoder_->vit_.get(), m->decoder_->goal_encoder_.get()}, load_weights);
  return m;
}

}  // namespace chimera
