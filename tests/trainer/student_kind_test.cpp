// `model.student.kind` (issue 14): config validation, the distillation rule, the report names,
// and students of every kind built from configs/tiny.yaml.
#include <gtest/gtest.h>

#include <string>

#include "trainer/config/config.h"
#include "trainer/config/config_error.h"
#include "trainer/model_factory.h"

namespace chimera {
namespace {

const std::string kTiny = std::string(CHIMERA_SOURCE_DIR) + "/configs/tiny.yaml";

config::Config with_kind(const std::string& kind, std::vector<std::string> overrides = {}) {
  config::Config c;
  for (const auto& o : overrides) config::apply_override(c, o);
  config::apply_override(c, "model.student.kind=" + kind);
  c.validate();
  return c;
}

std::string config_error(const std::vector<std::string>& overrides) {
  try {
    with_kind("kinaema", overrides);
  } catch (const config::ConfigError& e) {
    return e.what();
  }
  return "";
}

TEST(StudentKind, UnknownKindNamesTheKeyAndTheKinds) {
  config::Config c;
  config::apply_override(c, "model.student.kind=lstm");
  try {
    c.validate();
    FAIL() << "no error";
  } catch (const config::ConfigError& e) {
    EXPECT_EQ(std::string(e.what()), "model.student.kind: must be one of kinaema|moog|lru|ema|xlstm|gru (got 'lstm')");
  }
}

TEST(StudentKind, PerKindSizesAreValidated) {
  EXPECT_NE(config_error({"model.student.lru.r_max=1.0"}).find("model.student.lru.r_max"), std::string::npos);
  EXPECT_NE(config_error({"model.student.moog.heads=5"}).find("model.student.moog.heads"), std::string::npos);
  EXPECT_NE(config_error({"model.student.xlstm.forget_gate=tanh"}).find("model.student.xlstm.forget_gate"),
            std::string::npos);
  EXPECT_NE(config_error({"model.student.gru.hidden=0"}).find("model.student.gru.hidden"), std::string::npos);
  // Kinaema's shape ties to the teacher do not constrain the other kinds.
  EXPECT_NO_THROW(with_kind("gru", {"model.teacher.tokens=7"}));
  EXPECT_THROW(with_kind("kinaema", {"model.teacher.tokens=7"}), config::ConfigError);
}

TEST(StudentKind, DistillationRuleAtPaperSizes) {
  // Slot banks of teacher.tokens = 20 slots: kinaema (identity), ema (20 x 7680, mapped).
  EXPECT_TRUE(student_distillable(with_kind("kinaema")));
  EXPECT_TRUE(student_distillable(with_kind("ema")));
  // moog has 1024 tokens; flat states have no slots.
  for (const char* kind : {"moog", "lru", "xlstm", "gru"}) EXPECT_FALSE(student_distillable(with_kind(kind))) << kind;
  EXPECT_TRUE(student_distillable(with_kind("moog", {"model.student.moog.tokens=20"})));
  EXPECT_DOUBLE_EQ(effective_distill_weight(with_kind("gru")), 0.0);
  EXPECT_DOUBLE_EQ(effective_distill_weight(with_kind("ema")), 0.001);
  // The map exists only for ema (7680 != 3072) and only with L_dist on.
  EXPECT_EQ(student_options(with_kind("ema")).distill_dim, 3072);
  EXPECT_EQ(student_options(with_kind("ema", {"distill.weight=0"})).distill_dim, 0);
  EXPECT_EQ(student_options(with_kind("gru")).distill_dim, 0);
  // distill.memory_map=linear: a map for Kinaema too, never without L_dist.
  EXPECT_FALSE(student_options(with_kind("kinaema")).distill_map_always);
  EXPECT_TRUE(student_options(with_kind("kinaema", {"distill.memory_map=linear"})).distill_map_always);
  EXPECT_EQ(student_options(with_kind("kinaema", {"distill.memory_map=linear", "distill.weight=0"})).distill_dim, 0);
}

TEST(StudentKind, DisplayNames) {
  EXPECT_EQ(student_display_name(with_kind("kinaema")), "Chimera (ours)");
  EXPECT_EQ(student_display_name(with_kind("kinaema", {"distill.weight=0"})), "Kinaema");
  EXPECT_EQ(student_display_name(with_kind("gru")), "GRU");  // weight ignored: not distillable
  EXPECT_EQ(student_display_name(with_kind("ema")), "EMA (distilled)");
  EXPECT_EQ(student_display_name(with_kind("xlstm", {"distill.weight=0"})), "xLSTM");
}

TEST(StudentKind, EveryKindBuildsFromTheTinyConfig) {
  for (const char* kind : {"kinaema", "moog", "lru", "ema", "xlstm", "gru"}) {
    SCOPED_TRACE(kind);
    const auto c = config::load_config(kTiny, {std::string("model.student.kind=") + kind});
    auto s = make_student(c, false);
    auto m = s->init_memory(2);
    EXPECT_EQ(m.numel(), 2 * s->memory_values());
    m = s->update(m, torch::randn({2, s->options.memory.obs_dim}));
    const int64_t side = c.data.image_size;
    EXPECT_EQ(s->decode(m, torch::randn({2, 1, 3, side, side})).sizes(), (c10::IntArrayRef{2, 1, 12}));
    if (student_distillable(c)) {
      EXPECT_EQ(s->distill_memory(m).sizes(), (c10::IntArrayRef{2, c.model.teacher.tokens, c.model.teacher.dim}));
    }
  }
}

}  // namespace
}  // namespace chimera
