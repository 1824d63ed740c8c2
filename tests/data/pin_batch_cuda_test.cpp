// data::pin_batch (the loader's pin_memory option): every tensor of a batch moves to page-locked
// host memory with its values unchanged, so the training loops' non_blocking copies are async.
// The images stay uint8 there; data::normalize_on_device copies them to the GPU and normalizes
// them on it, bit-identical to the host computation. data::to_device_async takes host-made
// (pageable) tensors the same way.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "data/batch_loader.h"
#include "data/host_to_device.h"
#include "data/image_norm.h"
#include "test_util.h"

namespace chimera::data {
namespace {

TEST(PinBatch, EveryTensorPinnedValuesKept_CUDA) {
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";
  Batch b;
  b.length = 3;
  b.rgb = torch::randint(0, 256, {2, 3, 14, 14, 3}, torch::kUInt8);
  b.odometry = torch::randn({2, 3, 7});
  b.poses = torch::randn({2, 3, 7});
  QuerySet q;
  q.step = 2;
  q.images = torch::randint(0, 256, {2, 4, 14, 14, 3}, torch::kUInt8);
  q.translation = torch::randn({2, 4, 3});
  q.rotation = torch::randn({2, 4, 3, 3});
  q.is_alt = torch::zeros({2, 4}, torch::kBool);
  q.valid = torch::ones({2, 4}, torch::kBool);
  q.valid[1][3] = false;
  q.frame_index = torch::zeros({2, 4}, torch::kLong);
  b.queries.push_back(q);
  const Batch pinned = pin_batch(b);
  for (const auto* t : {&pinned.rgb, &pinned.odometry, &pinned.poses, &pinned.queries[0].images,
                        &pinned.queries[0].valid, &pinned.queries[0].rotation}) {
    EXPECT_TRUE(t->is_pinned());
    EXPECT_TRUE(t->device().is_cpu());
  }
  EXPECT_EQ(pinned.rgb.scalar_type(), torch::kUInt8);
  EXPECT_TRUE(torch::equal(pinned.rgb, b.rgb));
  EXPECT_TRUE(torch::equal(pinned.queries[0].rotation, b.queries[0].rotation));
  // A non_blocking copy from it arrives intact.
  const auto on_gpu = pinned.rgb.to(torch::kCUDA, /*non_blocking=*/true);
  torch::cuda::synchronize();
  EXPECT_TRUE(torch::equal(on_gpu.cpu(), b.rgb));
  // Normalized on the GPU: the same bits as on the host (padding included).
  const auto images = normalize_on_device(pinned.rgb, torch::kCUDA);
  const auto goals = normalize_on_device(pinned.queries[0].images, torch::kCUDA, pinned.queries[0].valid);
  EXPECT_TRUE(images.is_cuda());
  EXPECT_EQ(images.sizes(), (std::vector<int64_t>{2, 3, 3, 14, 14}));
  EXPECT_TRUE(torch::equal(images.cpu(), normalize_on_device(b.rgb, torch::kCPU)));
  EXPECT_TRUE(torch::equal(goals.cpu(), normalize_on_device(b.queries[0].images, torch::kCPU, b.queries[0].valid)));
  EXPECT_TRUE(torch::equal(goals[1][3].cpu(), torch::zeros({3, 14, 14})));
}

// Every pixel value in every channel: CUDA divides by 255 exactly as the CPU does.
TEST(NormalizeOnDevice, EveryPixelValueBitIdenticalToHost_CUDA) {
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";
  auto all = torch::arange(256, torch::kInt64).to(torch::kUInt8);
  auto u8 = torch::stack({all, all.flip(0), all.roll(85)}, -1).view({4, 8, 8, 3}).contiguous();
  EXPECT_TRUE(torch::equal(normalize_on_device(u8, torch::kCUDA).cpu(), normalize_on_device(u8, torch::kCPU)));
}

// A pageable host tensor reaches the GPU through pinned memory, values kept; pinned ones as they are.
TEST(PinBatch, ToDeviceAsyncCopiesPageableTensors_CUDA) {
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";
  const auto mask = torch::rand({4, 2, 16}) > 0.5;  // like a host-made MIM mask
  ASSERT_FALSE(mask.is_pinned());
  const auto on_gpu = to_device_async(mask, torch::kCUDA);
  EXPECT_TRUE(on_gpu.is_cuda());
  EXPECT_TRUE(torch::equal(on_gpu.cpu(), mask));
  const auto pinned = torch::arange(12, torch::kFloat32).pin_memory();
  EXPECT_TRUE(torch::equal(to_device_async(pinned, torch::kCUDA).cpu(), pinned));
}

// The loader with pin_memory hands out uint8 images in pinned memory.
TEST(PinBatch, LoaderBatchesAreUint8AndPinned_CUDA) {
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";
  const auto dir = testing::temp_dir("pin-loader");
  auto o = testing::tiny_options(dir + "/train.h5", "train", 3);
  simulate_split(o);
  {
    auto dataset = std::make_shared<EpisodeDataset>(o.out);
    SamplerOptions so;
    so.num_episodes = dataset->num_episodes();
    so.batch_size = 2;
    BatchOptions bo;
    bo.min_len = 8;
    bo.max_len = 12;
    bo.observed_queries = 2;
    bo.alt_queries = 2;
    LoaderOptions lo;
    lo.pin_memory = true;
    BatchLoader loader(dataset, so, bo, lo);
    const Batch b = loader.next();
    EXPECT_EQ(b.rgb.scalar_type(), torch::kUInt8);
    EXPECT_TRUE(b.rgb.is_pinned());
    EXPECT_EQ(b.queries.back().images.scalar_type(), torch::kUInt8);
    EXPECT_TRUE(b.queries.back().images.is_pinned());
    EXPECT_TRUE(torch::equal(normalize_on_device(b.rgb, torch::kCUDA).cpu(), normalize_on_device(b.rgb, torch::kCPU)));
  }
  testing::remove_tree(dir);
}

}  // namespace
}  // namespace chimera::data
