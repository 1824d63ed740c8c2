// The segment plan shared by the distiller and the cache builder.
#include <gtest/gtest.h>

#include "trainer/segment_plan.h"

namespace chimera::trainer {
namespace {

TEST(SegmentPlan, PaperSettingsOnAStrideFiveGrid) {
  // T in [50, 200], N = 4: L in [13, 50] on multiples of 5 -> 15, 20, ..., 50.
  const SegmentPlan plan(50, 200, 4, 5);
  EXPECT_EQ(plan.segment_lengths(), (std::vector<int64_t>{15, 20, 25, 30, 35, 40, 45, 50}));
  const auto draw = plan.with_segment_length(25);
  EXPECT_EQ(draw.length, 100);
  EXPECT_EQ(draw.ends, (std::vector<int64_t>{25, 50, 75, 100}));
}

TEST(SegmentPlan, EveryDrawIsOnTheGridTheCacheStores) {
  const SegmentPlan plan(8, 24, 4, 2);
  const auto stored = plan.ends_for_length(64);
  for (uint64_t random = 0; random < 50; ++random) {
    const auto draw = plan.draw(random * 7919);
    EXPECT_EQ(draw.ends.back(), draw.length);
    EXPECT_GE(draw.length, 8);
    EXPECT_LE(draw.length, 24);
    for (int64_t end : draw.ends) {
      EXPECT_EQ(end % 2, 0);
      EXPECT_TRUE(std::binary_search(stored.begin(), stored.end(), end)) << end;
    }
  }
  // L in {2, 4, 6}: the ends of L=2 (2..8), L=4 (4..16) and L=6 (6..24).
  EXPECT_EQ(stored, (std::vector<int64_t>{2, 4, 6, 8, 12, 16, 18, 24}));
}

TEST(SegmentPlan, ShortEpisodesOnlyGetTheEndsTheyCanHold) {
  const SegmentPlan plan(8, 24, 4, 2);
  EXPECT_EQ(plan.ends_for_length(9), (std::vector<int64_t>{2, 4, 6, 8}));
}

TEST(SegmentPlan, RefusesAGridThatFitsNoSegment) {
  EXPECT_THROW(SegmentPlan(8, 12, 4, 5), std::invalid_argument);
}

}  // namespace
}  // namespace chimera::trainer
