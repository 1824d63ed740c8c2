#include <gtest/gtest.h>

#include <map>
#include <set>

#include "data/episode_sampler.h"

namespace chimera::data {
namespace {

SamplerOptions opts(int64_t n, int64_t rank, int64_t world, int64_t batch, bool drop) {
  SamplerOptions o;
  o.num_episodes = n;
  o.rank = rank;
  o.world = world;
  o.batch_size = batch;
  o.drop = drop;
  o.seed = 17;
  return o;
}

TEST(EpisodeSampler, UnionOfShardsIsEveryEpisodeOnce) {
  for (int64_t world : {1, 2, 3, 4}) {
    std::multiset<int64_t> all;
    int64_t steps = -1;
    for (int64_t r = 0; r < world; ++r) {
      EpisodeSampler s(opts(24, r, world, 2, false));
      if (steps < 0) steps = s.steps_per_epoch();
      EXPECT_EQ(s.steps_per_epoch(), steps);
      for (int64_t e : s.rank_indices(3)) all.insert(e);
    }
    EXPECT_EQ(all.size(), 24u) << world;
    EXPECT_EQ(std::set<int64_t>(all.begin(), all.end()).size(), 24u);
  }
}

TEST(EpisodeSampler, PadAndDropGiveEqualSteps) {
  for (bool drop : {false, true}) {
    std::set<int64_t> covered;
    for (int64_t r = 0; r < 3; ++r) {
      EpisodeSampler s(opts(10, r, 3, 2, drop));
      EXPECT_EQ(s.steps_per_epoch(), drop ? 1 : 2);
      const auto idx = s.rank_indices(0);
      EXPECT_EQ(idx.size(), static_cast<size_t>(s.steps_per_epoch() * 2));
      covered.insert(idx.begin(), idx.end());
    }
    if (!drop) {
      EXPECT_EQ(covered.size(), 10u);  // padding only repeats
    } else {
      EXPECT_EQ(covered.size(), 6u);  // no duplicates
    }
  }
  EXPECT_THROW(EpisodeSampler(opts(3, 0, 2, 2, true)), std::invalid_argument);
  EXPECT_THROW(EpisodeSampler(opts(3, 2, 2, 1, false)), std::invalid_argument);
}

TEST(EpisodeSampler, DeterministicPerEpochShuffle) {
  EpisodeSampler a(opts(50, 0, 1, 5, false)), b(opts(50, 0, 1, 5, false));
  EXPECT_EQ(a.epoch_order(4), b.epoch_order(4));
  EXPECT_NE(a.epoch_order(4), a.epoch_order(5));
  auto o = opts(50, 0, 1, 5, false);
  o.seed = 18;
  EXPECT_NE(EpisodeSampler(o).epoch_order(4), a.epoch_order(4));
}

TEST(EpisodeSampler, ResumeContinuesTheSameSequence) {
  EpisodeSampler s(opts(13, 1, 2, 2, false));
  std::vector<std::vector<int64_t>> straight;
  SamplerState st;
  SamplerState saved;
  for (int k = 0; k < 20; ++k) {
    if (k == 7) saved = st;
    straight.push_back(s.batch(st));
    st = s.advance(st);
  }
  const auto restored = SamplerState::from_string(saved.to_string());
  EXPECT_EQ(restored, saved);
  EpisodeSampler fresh(opts(13, 1, 2, 2, false));
  st = restored;
  for (int k = 7; k < 20; ++k) {
    EXPECT_EQ(fresh.batch(st), straight[k]) << k;
    st = fresh.advance(st);
  }
  EXPECT_EQ(s.advance({0, 0}, s.steps_per_epoch()), (SamplerState{1, 0}));
  EXPECT_THROW(SamplerState::from_string("garbage"), std::invalid_argument);
}

}  // namespace
}  // namespace chimera::data
