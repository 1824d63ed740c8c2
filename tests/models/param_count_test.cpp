// Paper-size parameter counts against hand calculations (constructed, no forward run).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "models/history_transformer.h"
#include "models/memories/kinaema.h"
#include "models/mim_head.h"
#include "models/model_stats.h"
#include "models/observation_encoder.h"
#include "models/pose_decoder.h"
#include "models/student_model.h"
#include "models/teacher_model.h"
#include "tests/models/tiny_models.h"

namespace chimera::models {
namespace {

// Hand calculation, paper sizes (D = 384 ViT / decoder width, E = 3072).
constexpr int64_t kVit = 22056192;                   // vit_test.cpp: ViT-S/14 without mask_token
constexpr int64_t kObsEncoder = kVit + (384 * 64 + 64) + (7 * 64 + 64) + (64 * 64 + 64);  // 22,085,504
// Block at width w, MLP 4w, no LayerScale: norms 4w + qkv (3w^2 + 3w) + proj (w^2 + w) + fc1 (4w^2 + 4w) + fc2 (4w^2 + w)
constexpr int64_t block(int64_t w) { return 4 * w + 3 * w * w + 3 * w + w * w + w + 4 * w * w + 4 * w + 4 * w * w + w; }
static_assert(block(3072) == 113286144 && block(384) == 1774464, "block hand count");
constexpr int64_t kKinaema = 2 * 20 * 3072                  // memory0 + slot_embed
                             + (7232 * 3072 + 3072)         // correction
                             + 3 * block(3072) + 2 * 3072   // blocks + norm
                             + 3 * (2 * 3 * 3072 * 3072 + 2 * 3 * 3072);  // GRU gate
constexpr int64_t kCrossAttention = (384 * 384 + 384) + (384 * 768 + 768) + (384 * 384 + 384);
constexpr int64_t kDecoder = kVit + 2 * 768 /*norm_query, norm_memory*/ + kCrossAttention + 384 /*cls*/ +
                             4 * block(384) + 768 /*norm*/ + (384 * 384 + 384) + (384 * 12 + 12) /*head*/;
constexpr int64_t kLbht = (4160 * 3072 + 3072) + 20 * 3072 + 7 * block(3072) + 2 * 3072;
constexpr int64_t kMim = 2 * 768 + kCrossAttention + 2 * block(384) + 768 + (384 * 588 + 588);

static_assert(kKinaema == 532131840, "Kinaema");
static_assert(kDecoder == 29900556, "decoder");
static_assert(kLbht == 805853184, "LBHT");
static_assert(kMim == 4368972, "MIM head");

TEST(PaperSize, ObservationEncoderAndDecoder) {
  EXPECT_EQ(count_parameters(*ObservationEncoder(ObservationEncoderOptions{})), kObsEncoder);
  EXPECT_EQ(count_parameters(*PoseDecoder(PoseDecoderOptions{})), kDecoder);
  PoseDecoderOptions with_mask;
  with_mask.goal_encoder.mask_token = true;
  EXPECT_EQ(count_parameters(*PoseDecoder(with_mask)), kDecoder + 384);
  EXPECT_EQ(count_parameters(*MimHead(MimHeadOptions{})), kMim);
}

// The big ones (2.1 GB and 3.2 GB of float32) are built one at a time and freed.
class BigModels : public ::testing::Test {};

TEST_F(BigModels, KinaemaAndStudentTotal) {
  Kinaema k(KinaemaOptions{});
  EXPECT_EQ(count_parameters(*k), kKinaema);
  EXPECT_EQ(k->init_memory(1).numel(), 61440);
  // Student total = its three parts (the wrapper adds nothing): 584,117,900.
  EXPECT_EQ(kObsEncoder + kKinaema + kDecoder, 584117900);
}

TEST_F(BigModels, LbhtAndTeacherTotal) {
  HistoryTransformer lbht(HistoryTransformerOptions{});
  EXPECT_EQ(count_parameters(*lbht), kLbht);
  // The History Transformer is the LBHT minus the S x E bottleneck tokens (checked at tiny size).
  auto tiny_lbht = testing::tiny_transformer_options(true), tiny_ht = testing::tiny_transformer_options(false);
  EXPECT_EQ(count_parameters(*HistoryTransformer(tiny_lbht)) - count_parameters(*HistoryTransformer(tiny_ht)),
            tiny_lbht.tokens * tiny_lbht.dim);
  // Teacher total: obs encoder + LBHT + decoder (goal ViT with mask_token) + MIM: 862,208,600.
  EXPECT_EQ(kObsEncoder + kLbht + (kDecoder + 384) + kMim, 862208600);
}

TEST(Wrappers, TotalsAreTheSumOfTheParts) {
  // Checked at tiny size: the wrappers hold exactly their parts.
  StudentModel s(testing::tiny_student_options());
  const auto so = testing::tiny_student_options();
  EXPECT_EQ(count_parameters(*s), count_parameters(*ObservationEncoder(so.obs)) + count_parameters(*Kinaema(so.memory)) +
                                      count_parameters(*PoseDecoder(so.decoder)));
  const auto to = testing::tiny_teacher_options();
  TeacherModel t(to);
  EXPECT_EQ(count_parameters(*t), count_parameters(*ObservationEncoder(to.obs)) +
                                      count_parameters(*HistoryTransformer(to.transformer)) +
                                      count_parameters(*PoseDecoder(to.decoder)) + count_parameters(*MimHead(to.mim)));
}

}  // namespace
}  // namespace chimera::models
