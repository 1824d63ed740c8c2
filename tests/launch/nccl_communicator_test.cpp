// launch/nccl_communicator.h at world size 1 (skipped without a GPU): a one-rank NCCL
// communicator built without MPI (parent MPI_COMM_NULL, as a plain process would) runs every
// collective, and the results equal what one rank must give by hand: sum/avg/max of one
// contribution is that contribution, a broadcast from root 0 keeps the root's values, a gather
// is (1, ...). World::new_communicator hands a world of one a LocalCommunicator, so this is the
// only place the one-rank NCCL path runs (Communicator.NcclCollectives_CUDA needs >= 2 ranks).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "launch/nccl_communicator.h"

namespace chimera::launch {
namespace {

#if defined(CHIMERA_HAS_CUDA) && defined(CHIMERA_HAS_NCCL)

TEST(NcclCommunicator, WorldOfOneCollectives_CUDA) {
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";
  CommunicatorOptions options;
  options.backend = "nccl";
  options.timeout_s = 60;
  NcclCommunicator nccl(MPI_COMM_NULL, /*device_index=*/0, options, /*peer_queries=*/false);
  EXPECT_EQ(nccl.rank(), 0);
  EXPECT_EQ(nccl.size(), 1);
  EXPECT_EQ(nccl.backend(), "nccl");
  const auto cuda = torch::TensorOptions().device(torch::kCUDA, 0);

  // Sum over one rank of [0, 1, ..., 9] * 0.5 is the tensor itself: 4.5 at index 9.
  auto t = torch::arange(10, cuda.dtype(torch::kFloat)) * 0.5;
  nccl.all_reduce_async(t, ReduceOp::kSum, "sum")->wait();
  const auto sum = t.cpu();
  for (int64_t i = 0; i < 10; ++i) EXPECT_FLOAT_EQ(sum[i].item<float>(), 0.5f * static_cast<float>(i)) << i;

  auto big = torch::full({1 << 20}, 3.0f, cuda);  // large enough for NCCL's multi-chunk path
  nccl.all_reduce(big, ReduceOp::kSum);
  EXPECT_EQ(big.sum().item<double>(), 3.0 * (1 << 20));

  auto avg = torch::tensor({2.0f, -6.0f}, cuda.dtype(torch::kFloat)).to(torch::kBFloat16);
  nccl.all_reduce(avg, ReduceOp::kAvg);
  EXPECT_FLOAT_EQ(avg[0].item<float>(), 2.0f);
  EXPECT_FLOAT_EQ(avg[1].item<float>(), -6.0f);

  auto mx = torch::tensor({7, -1, 3}, cuda.dtype(torch::kLong));
  nccl.all_reduce(mx, ReduceOp::kMax);
  EXPECT_TRUE(torch::equal(mx.cpu(), torch::tensor({7, -1, 3}, torch::kLong)));

  // Broadcast from the only root: unchanged, bytes and all (int32 and double).
  auto b = torch::tensor({11, 22, 33, 44, 55}, cuda.dtype(torch::kInt));
  nccl.broadcast(b, 0);
  EXPECT_TRUE(torch::equal(b.cpu(), torch::tensor({11, 22, 33, 44, 55}, torch::kInt)));
  auto d = torch::full({2, 3}, 1.25, cuda.dtype(torch::kDouble));
  nccl.broadcast_async(d, 0, "double")->synchronize();
  EXPECT_EQ(d.sum().item<double>(), 7.5);
  EXPECT_THROW(nccl.broadcast(b, 1), c10::Error);  // no rank 1 in a world of one

  // Gather of one rank: a leading dimension of 1 holding the input.
  auto g = nccl.all_gather(torch::tensor({4.0f, 5.0f}, cuda), "gather");
  ASSERT_EQ(g.sizes(), (std::vector<int64_t>{1, 2}));
  EXPECT_EQ(g[0][1].item<float>(), 5.0f);

  nccl.barrier();
  EXPECT_THROW(nccl.all_reduce(torch::zeros({1})), CollectiveError);  // CPU tensors are refused
  nccl.shutdown();
}

#else

TEST(NcclCommunicator, WorldOfOneCollectives_CUDA) { GTEST_SKIP() << "built without CUDA/NCCL"; }

#endif

}  // namespace
}  // namespace chimera::launch
