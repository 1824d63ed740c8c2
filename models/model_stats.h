#pragma once
// Parameter counts and analytic FLOP estimates (for `chimera info` and the benchmarks).
// FLOPs count the matrix products only (one multiply-add = 2 FLOPs): linear layers, the patch
// convolution and attention's QK^T and AV. Norms, activations and softmax are ignored.
// All estimates are for batch 1.
#include <torch/torch.h>

#include <string>
#include <vector>

#include "models/history_transformer.h"
#include "models/memories/kinaema.h"
#include "models/mim_head.h"
#include "models/observation_encoder.h"
#include "models/pose_decoder.h"
#include "models/student_memory.h"
#include "models/vit.h"

namespace chimera::models {

// Number of parameter values of `module` (recursively); trainable_only counts requires_grad ones.
int64_t count_parameters(const torch::nn::Module& module, bool trainable_only = false);

struct ParameterCount {
  std::string name;  // direct child name, or "(own)" for parameters registered on the module itself
  int64_t params = 0;
};
// One entry per direct submodule (declaration order), plus "(own)" when non-zero.
std::vector<ParameterCount> parameter_breakdown(const torch::nn::Module& module);

// One pre-LN block: `tokens` queries over `tokens` keys.
double transformer_block_flops(int64_t dim, int64_t tokens, double mlp_ratio);
// One image through the ViT (CLS + patches).
double vit_flops(const ViTOptions& options);
// One frame: ViT + patch projection + odometry MLP.
double observation_encoder_flops(const ObservationEncoderOptions& options);
// One memory update M_{t-1}, õ_t -> M_t (observation encoding excluded).
double kinaema_update_flops(const KinaemaOptions& options);
// One memory update of any student memory kind (observation encoding excluded).
double student_memory_update_flops(const StudentMemoryOptions& options);
// Turning one memory state into the decoder's tokens (memory_tokens; 0 for Kinaema).
double student_memory_readout_flops(const StudentMemoryOptions& options);
// One forward of the (LB)HT over a prefix of T frames (observation encoding excluded).
double history_transformer_flops(const HistoryTransformerOptions& options, int64_t frames);
// `queries` goal images decoded from one memory of `memory_tokens` tokens of width memory_dim
// (goal encoder included; the memory's key/value projection counted once):
// pose_decoder_flops(q) = pose_decoder_flops(0) + q * pose_decoder_query_flops.
double pose_decoder_flops(const PoseDecoderOptions& options, int64_t memory_tokens, int64_t queries = 1);
// One goal image's share of pose_decoder_flops (its encoding, cross-attention, blocks and head).
double pose_decoder_query_flops(const PoseDecoderOptions& options, int64_t memory_tokens);
// MIM head for `queries` goal images (goal encoder excluded).
double mim_head_flops(const MimHeadOptions& options, int64_t patches, int64_t memory_tokens, int64_t queries = 1);

}  // namespace chimera::models
