// The segment plan shared by the batch builder, the distiller and the cache builder.
#include <gtest/gtest.h>

#include <algorithm>

#include "data/segment_plan.h"

namespace chimera::data {
namespace {

std::vector<int64_t> segment_lengths(const SegmentDraw& draw) {
  std::vector<int64_t> lengths;
  int64_t previous = 0;
  for (int64_t end : draw.ends) {
    lengths.push_back(end - previous);
    previous = end;
  }
  return lengths;
}

TEST(SegmentPlan, ThePapersPlanDrawsAnyIntegerLengthInEqualSegments) {
  // T ~ U[50, 200] in N = 4 segments (paper §3): every integer, ends as equal as integers allow.
  const SegmentPlan plan(50, 200, 4);
  ASSERT_EQ(plan.lengths().size(), 151u);
  EXPECT_EQ(plan.lengths().front(), 50);
  EXPECT_EQ(plan.lengths().back(), 200);
  EXPECT_EQ(plan.for_length(50).ends, (std::vector<int64_t>{13, 25, 38, 50}));
  EXPECT_EQ(plan.for_length(53).ends, (std::vector<int64_t>{14, 27, 40, 53}));
  EXPECT_EQ(plan.for_length(200).ends, (std::vector<int64_t>{50, 100, 150, 200}));
  for (int64_t T : plan.lengths()) {
    const auto lengths = segment_lengths(plan.for_length(T));
    ASSERT_EQ(lengths.size(), 4u);
    const auto [shortest, longest] = std::minmax_element(lengths.begin(), lengths.end());
    EXPECT_LE(*longest - *shortest, 1) << T;
    EXPECT_EQ(plan.for_length(T).ends.back(), T);
  }
}

TEST(SegmentPlan, AStrideKeepsTAndEveryEndOnItsGrid) {
  const SegmentPlan plan(50, 200, 4, 5);
  EXPECT_EQ(plan.lengths().size(), 31u);  // 50, 55, ..., 200
  // T = 55 = 5 * 11: ends 5 * ceil(n * 11 / 4) = 15, 30, 45, then 55.
  EXPECT_EQ(plan.for_length(55).ends, (std::vector<int64_t>{15, 30, 45, 55}));
  for (int64_t T : plan.lengths()) {
    const auto draw = plan.for_length(T);
    for (int64_t end : draw.ends) EXPECT_EQ(end % 5, 0) << T;
    const auto lengths = segment_lengths(draw);
    const auto [shortest, longest] = std::minmax_element(lengths.begin(), lengths.end());
    EXPECT_LE(*longest - *shortest, 5) << T;
    EXPECT_GE(*shortest, 5) << T;
  }
}

TEST(SegmentPlan, EveryDrawIsAmongTheEndsTheCacheStores) {
  const SegmentPlan plan(8, 24, 4, 2);
  EXPECT_EQ(plan.lengths(), (std::vector<int64_t>{8, 10, 12, 14, 16, 18, 20, 22, 24}));
  const auto stored = plan.ends_for_length(64);
  for (uint64_t random = 0; random < 50; ++random) {
    const auto draw = plan.draw(random * 7919);
    EXPECT_EQ(draw.ends.back(), draw.length);
    EXPECT_TRUE(std::binary_search(plan.lengths().begin(), plan.lengths().end(), draw.length));
    for (int64_t end : draw.ends) EXPECT_TRUE(std::binary_search(stored.begin(), stored.end(), end)) << end;
  }
  // T = 8 gives 2, 4, 6, 8; T = 10 gives 4, 6, 8, 10; ...; together every even number to 24.
  EXPECT_EQ(stored, (std::vector<int64_t>{2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24}));
}

TEST(SegmentPlan, ShortEpisodesOnlyGetTheEndsTheyCanHold) {
  const SegmentPlan plan(8, 24, 4, 2);
  EXPECT_EQ(plan.ends_for_length(9), (std::vector<int64_t>{2, 4, 6, 8}));
  // A sequence clamped to a 9-frame episode keeps the grid where it can.
  EXPECT_EQ(plan.for_length(9).ends, (std::vector<int64_t>{2, 4, 6, 9}));
  EXPECT_THROW(plan.for_length(3), std::invalid_argument);
}

TEST(SegmentPlan, RefusesSettingsThatLeaveNoLength) {
  EXPECT_THROW(SegmentPlan(8, 12, 4, 5), std::invalid_argument);  // 20 is the shortest T on the grid
  EXPECT_THROW(SegmentPlan(8, 7, 4, 1), std::invalid_argument);
  EXPECT_NO_THROW(SegmentPlan(8, 20, 4, 5));
  EXPECT_FALSE(SegmentPlan::fits(8, 12, 4, 5));
  EXPECT_TRUE(SegmentPlan::fits(8, 20, 4, 5));
  EXPECT_TRUE(SegmentPlan::fits(50, 200, 4, 1));
}

}  // namespace
}  // namespace chimera::data
