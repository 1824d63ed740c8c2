// data::pin_batch (the loader's pin_memory option): every tensor of a batch moves to page-locked
// host memory with its values unchanged, so the training loops' non_blocking copies are async.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "data/batch_loader.h"

namespace chimera::data {
namespace {

TEST(PinBatch, EveryTensorPinnedValuesKept_CUDA) {
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";
  Batch b;
  b.length = 3;
  b.rgb = torch::randn({2, 3, 3, 14, 14});
  b.odometry = torch::randn({2, 3, 7});
  b.poses = torch::randn({2, 3, 7});
  QuerySet q;
  q.step = 2;
  q.images = torch::randn({2, 4, 3, 14, 14});
  q.translation = torch::randn({2, 4, 3});
  q.rotation = torch::randn({2, 4, 3, 3});
  q.is_alt = torch::zeros({2, 4}, torch::kBool);
  q.valid = torch::ones({2, 4}, torch::kBool);
  q.frame_index = torch::zeros({2, 4}, torch::kLong);
  b.queries.push_back(q);
  const Batch pinned = pin_batch(b);
  for (const auto* t : {&pinned.rgb, &pinned.odometry, &pinned.poses, &pinned.queries[0].images,
                        &pinned.queries[0].valid, &pinned.queries[0].rotation}) {
    EXPECT_TRUE(t->is_pinned());
    EXPECT_TRUE(t->device().is_cpu());
  }
  EXPECT_TRUE(torch::equal(pinned.rgb, b.rgb));
  EXPECT_TRUE(torch::equal(pinned.queries[0].rotation, b.queries[0].rotation));
  // A non_blocking copy from it arrives intact.
  const auto on_gpu = pinned.rgb.to(torch::kCUDA, /*non_blocking=*/true);
  torch::cuda::synchronize();
  EXPECT_TRUE(torch::equal(on_gpu.cpu(), b.rgb));
}

}  // namespace
}  // namespace chimera::data
