// Manifest round trip and identity checks; the cache index over several shards;
// the prefetching reader; `cache verify` on damaged caches.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <thread>

#include "cache_fixtures.h"
#include "trainer/cache/cache_error.h"
#include "trainer/cache/cache_verify.h"
#include "trainer/cache/target_cache.h"
#include "trainer/cache/target_prefetcher.h"

namespace chimera::trainer::cache {
namespace {

using testing::FakeCache;
using testing::TempDir;

bool contains(const std::string& text, const std::string& part) { return text.find(part) != std::string::npos; }

TEST(CacheManifest, RoundTripsThroughYaml) {
  TempDir tmp;
  FakeCache fake;
  fake.dtype = TargetDtype::kBFloat16;
  const auto written = fake.write(tmp.path());
  const auto read = CacheManifest::read(tmp.path());
  EXPECT_EQ(read.to_yaml(), written.to_yaml());
  EXPECT_EQ(read.identity.dtype, TargetDtype::kBFloat16);
  EXPECT_EQ(read.shards.size(), 2u);
  EXPECT_EQ(read.total_targets, 6 * 12);  // ends of a 24-frame episode: 2, 4, ..., 24
}

TEST(CacheManifest, MalformedManifestsNameTheKey) {
  TempDir tmp;
  FakeCache().write(tmp.path());
  auto text = testing::read_bytes(tmp.path() / kManifestFile);
  const auto at = text.find("sha256:");
  testing::write_bytes(tmp.path() / kManifestFile, text.substr(0, at) + "sha25: x" + text.substr(text.find('\n', at)));
  try {
    CacheManifest::read(tmp.path());
    FAIL();
  } catch (const CacheError& e) {
    EXPECT_TRUE(contains(e.what(), "manifest.yaml: teacher: missing key 'sha256'")) << e.what();
  }
  EXPECT_THROW(CacheManifest::read(tmp.path() / "nowhere"), CacheError);
}

TEST(CacheManifest, DifferencesNameTeacherDataPlanAndShape) {
  const auto a = FakeCache().identity();
  auto b = a;
  EXPECT_TRUE(identity_differences(a, b, true, true).empty());
  b.teacher_sha256 = std::string(64, 'c');
  b.data_sha256 = std::string(64, 'd');
  b.plan.stride = 4;
  b.dim = 16;
  const auto diffs = identity_differences(a, b, true, true);
  ASSERT_EQ(diffs.size(), 4u);
  EXPECT_TRUE(contains(diffs[0], "teacher checkpoint")) << diffs[0];
  EXPECT_TRUE(contains(diffs[1], "data set")) << diffs[1];
  EXPECT_TRUE(contains(diffs[2], "segment plan") && contains(diffs[2], "stride=4")) << diffs[2];
  EXPECT_TRUE(contains(diffs[3], "target shape")) << diffs[3];
  EXPECT_EQ(identity_differences(a, b, false, false).size(), 3u);  // the distiller checks the plan by coverage
}

TEST(TargetCache, ReadsAnyEpisodesAndEndsAcrossShards) {
  TempDir tmp;
  FakeCache fake;
  fake.world = 3;
  fake.write(tmp.path());
  TargetCache cache(tmp.path());
  const std::vector<int64_t> episodes = {4, 1, 3}, ends = {6, 12, 18, 24};
  const auto t = cache.read(episodes, ends);
  ASSERT_EQ(t.sizes(), (std::vector<int64_t>{4, 3, 4, 8}));
  for (size_t n = 0; n < ends.size(); ++n)
    for (size_t b = 0; b < episodes.size(); ++b)
      EXPECT_TRUE(torch::equal(t[n][b], testing::pattern_target(episodes[b], ends[n], 4, 8)));
  EXPECT_EQ(cache.stats().hits, 12);
  EXPECT_EQ(cache.stats().bytes, 12 * 4 * 8 * 4);
  EXPECT_EQ(cache.ends_of(2), (std::vector<int64_t>{2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24}));
}

TEST(TargetCache, AMissingEndIsAnErrorNamingIt) {
  TempDir tmp;
  FakeCache fake;
  fake.lengths = {24, 24, 12, 24, 24, 24};  // episode 2 only has the ends of draws up to 12 frames
  fake.write(tmp.path());
  TargetCache cache(tmp.path());
  try {
    cache.read({0, 2}, {6, 12, 18, 24});
    FAIL() << "a missing target was substituted";
  } catch (const CacheError& e) {
    EXPECT_TRUE(contains(e.what(), "no target for episode 2 at end 18")) << e.what();
  }
  EXPECT_EQ(cache.stats().misses, 1);
}

TEST(TargetCache, RefusesATruncatedOrMissingShardAtOpen) {
  TempDir tmp;
  FakeCache().write(tmp.path());
  const auto shard = tmp.path() / shard_file_name(1, 2);
  const auto bytes = testing::read_bytes(shard);
  testing::write_bytes(shard, bytes.substr(0, bytes.size() - 10));
  try {
    TargetCache cache(tmp.path());
    FAIL();
  } catch (const CacheError& e) {
    EXPECT_TRUE(contains(e.what(), shard.string()) && contains(e.what(), "bytes")) << e.what();
  }
  std::filesystem::remove(shard);
  EXPECT_THROW(TargetCache cache(tmp.path()), CacheError);
}

TEST(TargetPrefetcher, ServesTheRequestedBatchFromTheBackgroundRead) {
  TempDir tmp;
  FakeCache().write(tmp.path());
  TargetCache cache(tmp.path());
  TargetPrefetcher prefetcher(cache);
  const std::vector<int64_t> ends = {4, 8, 12, 16};
  for (int step = 0; step < 5; ++step) {
    const std::vector<int64_t> episodes = {step % 6, (step + 3) % 6};
    prefetcher.request(episodes, ends);
    std::this_thread::sleep_for(std::chrono::milliseconds(step % 2 ? 5 : 0));
    EXPECT_TRUE(torch::equal(prefetcher.take(episodes, ends), cache.read(episodes, ends)));
  }
  EXPECT_EQ(prefetcher.prefetched(), 5);
  // Keys other than the pending request: read now, still right.
  prefetcher.request({0}, ends);
  EXPECT_TRUE(torch::equal(prefetcher.take({5}, ends), cache.read({5}, ends)));
  EXPECT_EQ(prefetcher.prefetched(), 5);
  // A background miss is rethrown by take().
  prefetcher.request({0}, {3});
  EXPECT_THROW(prefetcher.take({0}, {3}), CacheError);
}

// Pinned reads (a CUDA distiller's): the same values, in page-locked memory, from the
// synchronous path and from the background read alike.
TEST(TargetPrefetcher, PinnedReadsLandInPageLockedMemory_CUDA) {
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";
  TempDir tmp;
  FakeCache().write(tmp.path());
  TargetCache cache(tmp.path());
  const std::vector<int64_t> episodes = {1, 4}, ends = {4, 8, 12, 16};
  const auto plain = cache.read(episodes, ends);
  EXPECT_FALSE(plain.is_pinned());
  const auto pinned = cache.read(episodes, ends, /*pinned=*/true);
  EXPECT_TRUE(pinned.is_pinned());
  EXPECT_TRUE(torch::equal(pinned, plain));
  TargetPrefetcher prefetcher(cache, /*pin=*/true);
  prefetcher.request(episodes, ends);
  const auto background = prefetcher.take(episodes, ends);
  EXPECT_TRUE(background.is_pinned());
  EXPECT_TRUE(torch::equal(background.to(torch::kCUDA, true).cpu(), plain));
  const auto synchronous = prefetcher.take({5}, ends);  // not the pending request: read now
  EXPECT_TRUE(synchronous.is_pinned());
}

class Verify : public ::testing::Test {
 protected:
  void SetUp() override { FakeCache().write(tmp_.path()); }
  std::vector<std::string> problems() { return verify_cache(tmp_.path()).problems; }
  std::filesystem::path shard(int r) { return tmp_.path() / shard_file_name(r, 2); }
  TempDir tmp_;
};

TEST_F(Verify, AcceptsAnIntactCache) {
  const auto report = verify_cache(tmp_.path());
  EXPECT_TRUE(report.ok()) << (report.problems.empty() ? "" : report.problems[0]);
  EXPECT_EQ(report.shards, 2);
  EXPECT_EQ(report.targets, 72);  // 6 episodes x 12 ends
  EXPECT_EQ(report.episodes, 6);
}

TEST_F(Verify, NamesAFlippedByte) {
  auto bytes = testing::read_bytes(shard(1));
  bytes[bytes.size() - 7] ^= 0x20;  // inside the targets' last chunk
  testing::write_bytes(shard(1), bytes);
  const auto p = problems();
  ASSERT_FALSE(p.empty());
  EXPECT_TRUE(contains(p[0], shard(1).string()) && contains(p[0], "sha256 mismatch")) << p[0];
}

TEST_F(Verify, NamesATruncatedShard) {
  const auto bytes = testing::read_bytes(shard(0));
  testing::write_bytes(shard(0), bytes.substr(0, bytes.size() / 3));
  const auto p = problems();
  ASSERT_FALSE(p.empty());
  EXPECT_TRUE(contains(p[0], shard(0).string()) && contains(p[0], "truncated")) << p[0];
}

TEST_F(Verify, NamesAMissingShardAndAMissingManifest) {
  std::filesystem::remove(shard(1));
  auto p = problems();
  ASSERT_FALSE(p.empty());
  EXPECT_TRUE(contains(p[0], shard(1).string()) && contains(p[0], "missing")) << p[0];
  std::filesystem::remove(tmp_.path() / kManifestFile);
  p = problems();
  ASSERT_EQ(p.size(), 1u);
  EXPECT_TRUE(contains(p[0], "not a teacher-target cache")) << p[0];
}

TEST_F(Verify, NamesAShardWhoseIndexDoesNotMatchThePlan) {
  // A consistent shard (sha256 and size updated in the manifest) that lacks an end.
  FakeCache other;
  other.lengths = {24, 24, 24, 12, 24, 24};
  TempDir second;
  const auto m = other.write(second.path());
  std::filesystem::copy_file(second.path() / shard_file_name(1, 2), shard(1),
                             std::filesystem::copy_options::overwrite_existing);
  auto manifest = CacheManifest::read(tmp_.path());
  manifest.shards[1] = m.shards[1];
  manifest.total_targets = manifest.shards[0].targets + manifest.shards[1].targets;
  testing::write_bytes(tmp_.path() / kManifestFile, manifest.to_yaml());
  // The shard is self-consistent for a 12-frame episode 3; tamper the recorded length instead.
  EXPECT_TRUE(verify_cache(tmp_.path()).ok());
  manifest.identity.plan.max_len = 16;  // now the index holds ends the plan never asks for
  testing::write_bytes(tmp_.path() / kManifestFile, manifest.to_yaml());
  const auto p = problems();
  ASSERT_FALSE(p.empty());
  EXPECT_TRUE(contains(p[0], "index")) << p[0];
}

}  // namespace
}  // namespace chimera::trainer::cache
