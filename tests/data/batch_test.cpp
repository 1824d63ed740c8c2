#include <gtest/gtest.h>

#include <ATen/Parallel.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <set>
#include <thread>

#include "data/batch_loader.h"
#include "data/host_to_device.h"
#include "data/image_norm.h"
#include "models/pose.h"
#include "test_util.h"

namespace chimera::data {
namespace {

class BatchTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = testing::temp_dir("batch");
    auto o = testing::tiny_options(dir_ + "/train.h5", "train", 5);
    simulate_split(o);
    dataset_ = std::make_shared<EpisodeDataset>(o.out);
  }
  static void TearDownTestSuite() {
    dataset_.reset();
    testing::remove_tree(dir_);
  }
  // The sampler over the suite's episodes.
  static SamplerOptions sampler(int64_t batch_size, uint64_t seed) {
    SamplerOptions so;
    so.num_episodes = dataset_->num_episodes();
    so.batch_size = batch_size;
    so.seed = seed;
    return so;
  }
  // The first n batches of a fresh loader, and its state before batch save_at.
  static std::vector<Batch> first_batches(const SamplerOptions& so, const BatchOptions& bo, const LoaderOptions& lo,
                                          int n, int save_at, SamplerState& saved) {
    BatchLoader loader(dataset_, so, bo, lo);
    std::vector<Batch> batches;
    for (int k = 0; k < n; ++k) {
      if (k == save_at) saved = loader.state();
      batches.push_back(loader.next());
    }
    EXPECT_GE(loader.data_wait_seconds(), 0.0);
    return batches;
  }
  static std::string dir_;
  static std::shared_ptr<EpisodeDataset> dataset_;
};
std::string BatchTest::dir_;
std::shared_ptr<EpisodeDataset> BatchTest::dataset_;

// The host path the loaders used before images travelled as uint8: (..., H, W, 3) uint8 ->
// (..., 3, H, W) float32, verbatim.
torch::Tensor old_host_normalize(const torch::Tensor& rgb) {
  const auto mean = torch::tensor({0.485f, 0.456f, 0.406f}).view({3, 1, 1});
  const auto sd = torch::tensor({0.229f, 0.224f, 0.225f}).view({3, 1, 1});
  auto x = rgb.to(torch::kFloat32).movedim(-1, -3).div_(255.0f);
  return ((x - mean) / sd).contiguous();
}

// What the old BatchBuilder put in QuerySet::images: the normalized frames, zeros for padding.
torch::Tensor old_query_images(const QuerySet& q) {
  auto out = torch::zeros({q.images.size(0), q.images.size(1), 3, q.images.size(2), q.images.size(3)});
  for (int64_t b = 0; b < q.images.size(0); ++b)
    for (int64_t k = 0; k < q.images.size(1); ++k)
      if (q.valid[b][k].item<bool>()) out[b][k].copy_(old_host_normalize(q.images[b][k]));
  return out;
}

// For a CPU run the host tensor is used as it is: no copy, no pinning (which needs CUDA).
TEST(ToDeviceAsync, OnTheCpuIsTheTensorItself) {
  const auto mask = torch::rand({4, 2, 16}) > 0.5;
  const auto same = to_device_async(mask, torch::kCPU);
  EXPECT_EQ(same.data_ptr(), mask.data_ptr());
  EXPECT_FALSE(same.is_pinned());
}

TEST(ImageNorm, RoundTripAndValues) {
  auto u8 = torch::randint(0, 256, {2, 5, 4, 3}, torch::kUInt8);
  auto x = normalize_images(u8);
  EXPECT_EQ(x.sizes(), (std::vector<int64_t>{2, 3, 5, 4}));
  EXPECT_TRUE(torch::equal(denormalize_images(x), u8));
  auto white = normalize_images(torch::full({1, 1, 3}, 255, torch::kUInt8));
  EXPECT_NEAR(white[0][0][0].item<float>(), (1 - 0.485) / 0.229, 1e-5);
}

TEST(ImageNorm, OnDeviceEqualsTheOldHostFormulaBitForBit) {
  // Every pixel value in every channel, with leading dims as a batch has them.
  auto all = torch::arange(256, torch::kInt64).to(torch::kUInt8);
  auto u8 = torch::stack({all, all.flip(0), all.roll(85)}, -1).view({2, 2, 8, 8, 3}).contiguous();
  const auto x = normalize_on_device(u8, torch::kCPU);
  EXPECT_EQ(x.sizes(), (std::vector<int64_t>{2, 2, 3, 8, 8}));
  EXPECT_EQ(x.scalar_type(), torch::kFloat32);
  EXPECT_TRUE(x.is_contiguous());
  EXPECT_TRUE(torch::equal(x, old_host_normalize(u8)));
  EXPECT_TRUE(torch::equal(normalize_images(u8), old_host_normalize(u8)));
  // A non-contiguous view (as Batch::rgb.narrow(1, ...)) gives the same numbers.
  EXPECT_TRUE(
      torch::equal(normalize_on_device(u8.narrow(1, 1, 1), torch::kCPU), old_host_normalize(u8).narrow(1, 1, 1)));
  // valid = false entries become exactly 0, the others are unchanged.
  const auto valid = torch::tensor({true, false, false, true}, torch::kBool).view({2, 2});
  const auto masked = normalize_on_device(u8, torch::kCPU, valid);
  EXPECT_TRUE(torch::equal(masked[0][0], x[0][0]));
  EXPECT_TRUE(torch::equal(masked[1][1], x[1][1]));
  EXPECT_TRUE(torch::equal(masked[0][1], torch::zeros({3, 8, 8})));
  EXPECT_TRUE(torch::equal(masked[1][0], torch::zeros({3, 8, 8})));
  EXPECT_THROW(normalize_on_device(u8.to(torch::kFloat32), torch::kCPU), c10::Error);
  EXPECT_THROW(normalize_on_device(u8, torch::kCPU, valid.view({4})), c10::Error);
}

TEST_F(BatchTest, ShapesAndGroundTruth) {
  BatchOptions bo;
  bo.min_len = 10;
  bo.max_len = 20;
  bo.segments = 4;
  bo.observed_queries = 3;
  bo.alt_queries = 2;
  BatchBuilder builder(dataset_, bo);
  const Batch b = builder.build({0, 3, 4}, 123);
  const int64_t T = b.length;
  ASSERT_GE(T, 10);
  ASSERT_LE(T, 20);
  EXPECT_EQ(b.rgb.sizes(), (std::vector<int64_t>{3, T, 28, 28, 3}));
  EXPECT_EQ(b.rgb.scalar_type(), torch::kUInt8);
  EXPECT_EQ(b.odometry.sizes(), (std::vector<int64_t>{3, T, 7}));
  EXPECT_EQ(b.poses.sizes(), (std::vector<int64_t>{3, T, 7}));
  EXPECT_TRUE(torch::allclose(b.odometry.select(1, 0), models::identity_pose({3}, torch::kFloat32)));
  ASSERT_EQ(b.queries.size(), 4u);
  EXPECT_EQ(b.queries.back().step, T - 1);
  for (const auto& q : b.queries) {
    EXPECT_EQ(q.images.sizes(), (std::vector<int64_t>{3, 5, 28, 28, 3}));
    EXPECT_EQ(q.images.scalar_type(), torch::kUInt8);
    EXPECT_EQ(q.translation.sizes(), (std::vector<int64_t>{3, 5, 3}));
    EXPECT_EQ(q.rotation.sizes(), (std::vector<int64_t>{3, 5, 3, 3}));
    for (int64_t s = 0; s < 3; ++s)
      for (int64_t k = 0; k < 5; ++k) {
        if (!q.valid[s][k].item<bool>()) continue;
        const int64_t f = q.frame_index[s][k].item<int64_t>();
        if (!q.is_alt[s][k].item<bool>()) {
          ASSERT_GE(f, 0);
          ASSERT_LE(f, q.step);
          EXPECT_TRUE(torch::equal(q.images[s][k], b.rgb[s][f]));
          auto rel = models::relative_pose(b.poses[s][q.step].to(torch::kFloat64), b.poses[s][f].to(torch::kFloat64));
          EXPECT_TRUE(torch::allclose(q.translation[s][k].to(torch::kFloat64), rel.translation, 1e-4, 1e-4));
        }
      }
  }
  // A query of the current frame itself has the identity relative pose.
  BatchOptions all = bo;
  all.observed_queries = -1;
  all.alt_queries = 0;
  all.segments = 1;
  const Batch c = BatchBuilder(dataset_, all).build({1}, 5);
  const auto& q = c.queries[0];
  EXPECT_EQ(q.images.size(1), c.length);
  EXPECT_LT(q.translation[0][c.length - 1].abs().max().item<float>(), 1e-6);
  EXPECT_TRUE(torch::allclose(q.rotation[0][c.length - 1], torch::eye(3), 1e-5, 1e-5));
}

// The batch's segment ends are the plan's for its T, and its query steps the ends minus one.
TEST_F(BatchTest, SegmentEndsAndQueryStepsFollowTheSegmentPlan) {
  BatchOptions bo;
  bo.min_len = 10;
  bo.max_len = 24;
  bo.segments = 4;
  bo.stride = 2;
  bo.observed_queries = 1;
  bo.alt_queries = 1;
  const BatchBuilder builder(dataset_, bo);
  std::set<int64_t> seen;
  for (uint64_t seed = 0; seed < 12; ++seed) {
    const Batch b = builder.build({0, 1}, seed);
    EXPECT_EQ(b.length % 2, 0);
    seen.insert(b.length);
    EXPECT_EQ(b.segment_ends, builder.plan().for_length(b.length).ends);
    ASSERT_EQ(b.queries.size(), 4u);
    for (size_t n = 0; n < 4; ++n) EXPECT_EQ(b.queries[n].step, b.segment_ends[n] - 1);
  }
  EXPECT_GT(seen.size(), 2u);  // lengths vary from batch to batch
}

TEST_F(BatchTest, AlternativeQueriesWereSeenByTheirStep) {
  BatchOptions bo;
  bo.min_len = 48;
  bo.max_len = 48;
  bo.random_window = false;
  bo.segments = 3;
  bo.observed_queries = 1;
  bo.alt_queries = 8;
  const Batch b = BatchBuilder(dataset_, bo).build({2}, 9);
  int64_t file_local;
  auto& file = dataset_->file_of(2, file_local);
  auto first_seen = file.read_alt_first_seen(file_local);
  auto alt_poses = file.read_alt_poses(file_local);
  int64_t n_alt = 0;
  for (const auto& q : b.queries)
    for (int64_t k = 0; k < q.images.size(1); ++k) {
      if (!q.valid[0][k].item<bool>() || !q.is_alt[0][k].item<bool>()) continue;
      ++n_alt;
      // Identify the view by its ground truth: some alt view with first_seen <= step matches.
      bool found = false;
      for (int64_t a = 0; a < alt_poses.size(0) && !found; ++a) {
        auto rel = models::relative_pose(b.poses[0][q.step].to(torch::kFloat64), alt_poses[a].to(torch::kFloat64));
        found = first_seen[a].item<int32_t>() <= q.step &&
                torch::allclose(rel.translation.to(torch::kFloat32), q.translation[0][k], 1e-4, 1e-4);
      }
      EXPECT_TRUE(found);
    }
  EXPECT_GT(n_alt, 0);
}

TEST_F(BatchTest, LoaderIsDeterministicAndResumes) {
  const SamplerOptions so = sampler(2, 3);
  BatchOptions bo;
  bo.min_len = 8;
  bo.max_len = 16;
  bo.observed_queries = 2;
  bo.alt_queries = 2;
  LoaderOptions lo;
  lo.threads = 2;
  lo.prefetch = 3;
  lo.seed = 11;
  SamplerState saved;
  const std::vector<Batch> straight = first_batches(so, bo, lo, 7, 4, saved);
  lo.threads = 1;
  BatchLoader resumed(dataset_, so, bo, lo, saved);
  for (int k = 4; k < 7; ++k) {
    const Batch b = resumed.next();
    EXPECT_EQ(b.episodes, straight[k].episodes);
    EXPECT_EQ(b.starts, straight[k].starts);
    EXPECT_TRUE(torch::equal(b.rgb, straight[k].rgb));
    EXPECT_TRUE(torch::equal(b.queries[0].translation, straight[k].queries[0].translation));
  }
}

// Length curriculum: batch k draws T <= m_k = min_len + ceil((max_len - min_len)(k + 1)/R),
// or, held at min_len for the first H batches, (k + 1 - H) in place of (k + 1).
// The loader numbers batches across epochs (5 episodes, batch 1: 5 per epoch), so the ramp
// runs on through epoch boundaries, ends at max_len after R batches, and a resumed loader
// continues it where it stopped.
TEST_F(BatchTest, LengthCurriculumStartsShortAndReachesMaxLen) {
  BatchOptions bo;
  bo.min_len = 4;
  bo.max_len = 24;
  bo.length_ramp_batches = 10;
  const BatchBuilder builder(dataset_, bo);
  EXPECT_EQ(builder.longest_at(0), 6);  // 4 + ceil(20 / 10)
  EXPECT_EQ(builder.longest_at(4), 14);
  EXPECT_EQ(builder.longest_at(9), 24);
  EXPECT_EQ(builder.longest_at(1000), 24);
  bo.length_ramp_batches = 0;
  EXPECT_EQ(BatchBuilder(dataset_, bo).longest_at(0), 24);  // off
  bo.length_ramp_batches = 10;
  // Held at min_len for H = 5 batches, then the same ramp, 5 batches later.
  bo.length_hold_batches = 5;
  const BatchBuilder held(dataset_, bo);
  EXPECT_EQ(held.longest_at(0), 4);
  EXPECT_EQ(held.longest_at(4), 4);
  EXPECT_EQ(held.longest_at(5), 6);
  EXPECT_EQ(held.longest_at(9), 14);
  EXPECT_EQ(held.longest_at(14), 24);
  bo.length_hold_batches = 0;

  const SamplerOptions so = sampler(1, 5);
  LoaderOptions lo;
  lo.threads = 2;
  lo.seed = 7;
  SamplerState saved;
  std::vector<int64_t> lengths;
  for (const Batch& b : first_batches(so, bo, lo, 40, 7, saved)) lengths.push_back(b.length);
  for (int k = 0; k < 40; ++k) {
    EXPECT_GE(lengths[k], bo.min_len) << k;
    EXPECT_LE(lengths[k], builder.longest_at(k)) << k;
  }
  EXPECT_GT(*std::max_element(lengths.begin() + 10, lengths.end()), 20);  // the whole range once ramped
  BatchLoader resumed(dataset_, so, bo, lo, saved);
  for (int k = 7; k < 12; ++k) EXPECT_EQ(resumed.next().length, lengths[k]) << k;
}

// The loader's batches hold the frames as stored (uint8, channel-last); normalized with
// normalize_on_device they equal, bit for bit, the float32 batches of the old host path.
TEST_F(BatchTest, LoaderBatchNormalizedOnDeviceEqualsTheOldFloatPath) {
  const SamplerOptions so = sampler(3, 5);
  BatchOptions bo;
  bo.min_len = 12;
  bo.max_len = 24;
  bo.segments = 3;
  bo.observed_queries = 2;
  bo.alt_queries = 6;  // more than some windows have eligible: padding queries
  LoaderOptions lo;
  lo.seed = 17;
  BatchLoader loader(dataset_, so, bo, lo);
  int64_t padded = 0;
  for (int k = 0; k < 3; ++k) {
    const Batch b = loader.next();
    ASSERT_EQ(b.rgb.scalar_type(), torch::kUInt8);
    ASSERT_EQ(b.rgb.dim(), 5);
    EXPECT_EQ(b.rgb.size(4), 3);
    EXPECT_FALSE(b.rgb.is_pinned());  // pin_memory off (pin_batch_cuda_test.cpp covers it on)
    // The frames exactly as read from the file, and normalized as the old builder did.
    std::vector<torch::Tensor> frames;
    for (size_t s = 0; s < b.episodes.size(); ++s) {
      int64_t local = 0;
      auto& file = dataset_->file_of(b.episodes[s], local);
      frames.push_back(file.read_rgb(local, b.starts[s], b.length));
    }
    const auto stored = torch::stack(frames);
    EXPECT_TRUE(torch::equal(b.rgb, stored));
    const auto images = normalize_on_device(b.rgb, torch::kCPU);
    EXPECT_TRUE(torch::equal(images, old_host_normalize(stored)));
    for (const auto& q : b.queries) {
      ASSERT_EQ(q.images.scalar_type(), torch::kUInt8);
      padded += q.valid.logical_not().sum().item<int64_t>();
      const auto goals = normalize_on_device(q.images, torch::kCPU, q.valid);
      EXPECT_TRUE(torch::equal(goals, old_query_images(q)));
      // Observed queries are the (normalized) window frames, as before.
      for (int64_t s = 0; s < q.images.size(0); ++s)
        for (int64_t j = 0; j < q.images.size(1); ++j)
          if (q.valid[s][j].item<bool>() && !q.is_alt[s][j].item<bool>()) {
            EXPECT_TRUE(torch::equal(goals[s][j], images[s][q.frame_index[s][j].item<int64_t>()]));
          }
    }
  }
  EXPECT_GT(padded, 0);  // the padding case was exercised
}

TEST_F(BatchTest, LoaderSurfacesDataErrors) {
  auto missing = std::make_shared<EpisodeDataset>(dir_ + "/nope.h5");
  EXPECT_THROW(missing->num_episodes(), DataError);
}

// The loader's workers run their torch ops on one thread each (no OpenMP team per worker), and
// the thread that made the loader keeps its intra-op thread count even if it had not used it yet.
// In a fresh process (threadsafe death-test style re-executes the binary for this test alone):
// earlier loaders in this one have already lowered the default that new threads start from.
TEST_F(BatchTest, LoaderWorkersLeaveTheCallersIntraOpThreadsAlone) {
  if (std::thread::hardware_concurrency() < 2 || std::getenv("OMP_NUM_THREADS"))
    GTEST_SKIP() << "needs >= 2 cores and no OMP_NUM_THREADS";
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  auto check = [] {
    int fresh = 0, caller = 0;
    std::thread([&] { fresh = at::get_num_threads(); }).join();  // what a new thread starts with
    std::thread([&] {
      LoaderOptions lo;
      lo.threads = 2;
      BatchLoader loader(dataset_, sampler(2, 1), BatchOptions{}, lo);
      for (int k = 0; k < 3; ++k) loader.next();
      caller = at::get_num_threads();  // this thread's first use: after the workers started
    }).join();
    int after = 0;  // the workers' setting, visible as the default of threads started after them
    std::thread([&] { after = at::get_num_threads(); }).join();
    std::fprintf(stderr, "fresh thread %d, loader's caller %d, thread after the workers %d\n", fresh, caller, after);
    std::exit(fresh > 1 && caller == fresh && after == 1 ? 0 : 1);
  };
  EXPECT_EXIT(check(), ::testing::ExitedWithCode(0), "");
}

}  // namespace
}  // namespace chimera::data
