// The segment plan shared by the batch builder, the distiller, the cache builder and the config's
// validation: the one place its contract is tested (any drawable T, ends as equal as the grid
// allows, settings that leave no T refused with their keys named).
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <set>

#include "data/rng.h"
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
  Rng rng(3);
  for (int k = 0; k < 50; ++k) {
    const auto draw = plan.draw(rng);
    EXPECT_EQ(draw.ends.back(), draw.length);
    EXPECT_TRUE(std::binary_search(plan.lengths().begin(), plan.lengths().end(), draw.length));
    for (int64_t end : draw.ends) EXPECT_TRUE(std::binary_search(stored.begin(), stored.end(), end)) << end;
  }
  // T = 8 gives 2, 4, 6, 8; T = 10 gives 4, 6, 8, 10; ...; together every even number to 24.
  EXPECT_EQ(stored, (std::vector<int64_t>{2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24}));
}

TEST(SegmentPlan, DrawsEveryLengthUniformlyAndOnlyFromTheSeed) {
  const SegmentPlan plan(50, 200, 4);
  Rng rng(11), again(11);
  std::vector<int64_t> counts(201, 0);
  for (int k = 0; k < 15100; ++k) {
    const auto draw = plan.draw(rng);
    ASSERT_GE(draw.length, 50);
    ASSERT_LE(draw.length, 200);
    EXPECT_EQ(draw.ends, plan.for_length(draw.length).ends);
    ++counts[draw.length];
    EXPECT_EQ(plan.draw(again).length, draw.length);  // the same seed, the same draws
  }
  // Any integer T in [50, 200], about 100 times each (a loose bound: 6 standard deviations).
  for (int64_t T = 50; T <= 200; ++T) {
    EXPECT_GT(counts[T], 40) << T;
    EXPECT_LT(counts[T], 160) << T;
  }
}

// The length curriculum's cap and a batch's short episode limit the draw, not the rule.
TEST(SegmentPlan, ADrawKeepsUnderTheCapAndWithinTheShortestEpisode) {
  const SegmentPlan plan(8, 24, 4, 2);
  Rng rng(5);
  std::set<int64_t> capped;
  for (int k = 0; k < 200; ++k) capped.insert(plan.draw(rng, /*longest=*/13).length);
  EXPECT_EQ(capped, (std::set<int64_t>{8, 10, 12}));
  for (int k = 0; k < 20; ++k) EXPECT_EQ(plan.draw(rng, /*longest=*/3).length, 8);  // below every length: the shortest
  std::set<int64_t> clamped;
  for (int k = 0; k < 200; ++k) {
    const auto draw = plan.draw(rng, /*longest=*/24, /*available=*/11);
    EXPECT_EQ(draw.ends, plan.for_length(draw.length).ends);
    clamped.insert(draw.length);
  }
  EXPECT_EQ(clamped, (std::set<int64_t>{8, 10, 11}));  // 12 and longer are clamped to the 11 frames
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
  EXPECT_TRUE(SegmentPlan::fits(4, 8, 6, 1));  // more segments than min_len: T starts at 6
  // The refusal names the settings (the config's keys) it came from.
  try {
    SegmentPlan(8, 12, 4, 5);
    FAIL();
  } catch (const std::invalid_argument& e) {
    const std::string what = e.what();
    for (const char* key : {"distill.min_len=8", "distill.max_len=12", "cache.stride=5", "4 segments"})
      EXPECT_NE(what.find(key), std::string::npos) << key << " in " << what;
  }
}

// Settings the plan cannot judge are refused before any length is looked for; the config
// reports those with its own checks (trainer/config/config.cpp).
TEST(SegmentPlan, RefusesSettingsItCannotJudge) {
  EXPECT_TRUE(SegmentPlan::valid_settings(8, 8, 1, 1));
  for (const auto& [min_len, max_len, segments, stride] :
       std::vector<std::array<int64_t, 4>>{{0, 8, 1, 1}, {8, 7, 1, 1}, {8, 8, 0, 1}, {8, 8, 1, 0}}) {
    EXPECT_FALSE(SegmentPlan::valid_settings(min_len, max_len, segments, stride));
    EXPECT_THROW(SegmentPlan(min_len, max_len, segments, stride), std::invalid_argument);
  }
}

}  // namespace
}  // namespace chimera::data
