#include "trainer/model_factory.h"

#include <iostream>
#include <mutex>
#include <stdexcept>

#include "launch/rank_zero.h"
#include "models/memories/memory_factory.h"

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
  o.odom_scale_m = c.model.encoder.odom_scale_m;
  o.odom_scale_deg = c.model.encoder.odom_scale_deg;
  o.odom_linear = c.model.encoder.odom_embed == "linear";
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

models::StudentMemoryOptions student_memory_options(const config::Config& c) {
  const auto& s = c.model.student;
  const auto obs = observation_encoder_options(c);
  models::StudentMemoryOptions o;
  o.kind = s.kind;
  o.obs_dim = obs.out_dim();
  o.token_dim = c.model.decoder.dim;
  o.obs_patches = obs.vit.num_patches();
  o.obs_patch_dim = obs.patch_proj_dim;
  o.obs_odom_dim = obs.odom_dim;
  static_cast<models::KinaemaSizes&>(o) = s;
  o.gru = s.gru;
  o.lru = s.lru;
  o.xlstm = s.xlstm;
  o.moog = s.moog;
  o.ema = s.ema;
  return o;
}

models::StudentModelOptions student_options(const config::Config& c) {
  models::StudentModelOptions o;
  o.obs = observation_encoder_options(c);
  o.memory = student_memory_options(c);
  const models::StudentMemoryShape shape = models::student_memory_shape(o.memory);
  o.decoder = pose_decoder_options(c, shape.token_dim, /*mask_token=*/false);
  // The distillation map exists only when L_dist is on, and then when the slots need a width
  // change or distill.memory_map asks for it.
  if (c.distill.weight > 0 && student_distillable(c)) {
    o.distill_dim = c.model.teacher.dim;
    o.distill_map_always = c.distill.memory_map == "linear";
  }
  return o;
}

bool student_distillable(const config::Config& c) {
  const models::StudentMemoryShape shape = models::student_memory_shape(student_memory_options(c));
  return shape.slots > 0 && shape.slots == c.model.teacher.tokens;
}

double effective_distill_weight(const config::Config& c) {
  const double weight = c.distill.weight;
  if (weight <= 0 || student_distillable(c)) return weight;
  static std::once_flag warned;
  std::call_once(warned, [&] {
    launch::rank_zero_only([&] {
      std::cerr << "[distill] model.student.kind=" << c.model.student.kind
                << ": its memory has no bank of model.teacher.tokens (" << c.model.teacher.tokens
                << ") slots to map onto the teacher's bottleneck; training with L_RPE only (distill.weight=" << weight
                << " ignored)\n";
    });
  });
  return 0.0;
}

models::TeacherModelOptions teacher_options(const config::Config& c) {
  const auto& t = c.model.teacher;
  const auto& d = c.model.decoder;
  models::TeacherModelOptions o;
  o.obs = observation_encoder_options(c);
  o.transformer.pose_embedding = t.pose_embedding == "newest";
  o.transformer.obs_dim = o.obs.out_dim() + (o.transformer.pose_embedding ? models::kFramePoseChannels : 0);
  o.transformer.dim = t.dim;
  o.transformer.layers = t.layers;
  o.transformer.heads = t.heads;
  o.transformer.mlp_ratio = t.mlp_ratio;
  o.transformer.bottleneck = t.bottleneck;
  o.transformer.tokens = t.tokens;
  o.transformer.causal = t.causal;
  o.transformer.timestep_age = t.timestep_index == "age";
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
void load_encoder_weights(const config::Config& c, models::ViTImpl& vit) {
  if (c.model.encoder.weights.empty()) return;
  try {
    vit.load_weights(c.model.encoder.weights);
  } catch (const std::runtime_error& err) {
    throw std::runtime_error(std::string("model.encoder.weights: ") + err.what());
  }
}

void prepare_vits(const config::Config& c, std::initializer_list<models::ViTImpl*> vits, bool load_weights) {
  for (auto* vit : vits) {
    if (load_weights) load_encoder_weights(c, *vit);
    vit->set_frozen(c.model.encoder.freeze);
  }
}
}  // namespace

std::string student_display_name(const config::Config& c) {
  const std::string& kind = c.model.student.kind;
  const bool distilled = c.distill.weight > 0 && student_distillable(c);
  if (kind == "kinaema") return distilled ? "Chimera (ours)" : "Kinaema";
  const std::string& name = models::student_memory_display_name(kind);
  return distilled ? name + " (distilled)" : name;
}

models::ActivationCheckpointing activation_checkpointing(const config::Config& c) {
  const std::string& mode = c.train.activation_checkpointing;
  if (mode != "none" && mode != "encoder" && mode != "full") {
    throw std::invalid_argument("train.activation_checkpointing: expected none|encoder|full, got '" + mode + "'");
  }
  models::ActivationCheckpointing a;
  a.encoder = mode != "none";
  a.sequence = mode == "full";
  a.encoder_chunk = c.train.recompute_chunk;
  return a;
}

models::StudentModel make_student(const config::Config& c, bool load_weights) {
  models::StudentModel m(student_options(c));
  prepare_vits(c, {m->obs_encoder_->vit_.get(), m->decoder_->goal_encoder_.get()}, load_weights);
  m->set_activation_checkpointing(activation_checkpointing(c));
  return m;
}

models::TeacherModel make_teacher(const config::Config& c, bool load_weights) {
  models::TeacherModel m(teacher_options(c));
  prepare_vits(c, {m->obs_encoder_->vit_.get(), m->decoder_->goal_encoder_.get()}, load_weights);
  m->set_activation_checkpointing(activation_checkpointing(c));
  return m;
}

models::EncoderPretrainer make_encoder_pretrainer(const config::Config& c, bool load_weights) {
  models::EncoderPretrainer m(vit_options(c));
  if (load_weights) load_encoder_weights(c, *m->vit_);
  const models::ActivationCheckpointing recompute = activation_checkpointing(c);
  if (recompute.encoder) m->vit_->set_activation_checkpointing(recompute.encoder_chunk);
  return m;
}

}  // namespace chimera
