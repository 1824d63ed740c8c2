// Collectives, signals and rank-0 helpers. Every test here runs at world size 1
// (plain ctest) and under `mpirun -np 2/3` (tests/mpi_tests.cmake).
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstdlib>

#include "launch/rank_zero.h"
#include "launch/signals.h"
#include "launch/world.h"

namespace chimera::launch {
namespace {

bool contains(const std::string& text, const std::string& part) { return text.find(part) != std::string::npos; }

// One CPU communicator for the whole binary (creating one is collective).
Communicator& comm() {
  static CommunicatorPtr c = [] {
    CommunicatorOptions options;
    options.timeout_s = 60;
    return World::init({/*use_cuda=*/false}).new_communicator(options, torch::Device(torch::kCPU));
  }();
  return *c;
}

TEST(Communicator, MatchesTheWorld) {
  auto& world = World::get();
  EXPECT_EQ(comm().rank(), world.rank());
  EXPECT_EQ(comm().size(), world.size());
  EXPECT_EQ(comm().backend(), world.size() == 1 ? "local" : "mpi");
  EXPECT_GE(world.local_rank(), 0);
  EXPECT_LT(world.local_rank(), world.local_size());
}

TEST(Communicator, AllReduceSumAvgMaxMin) {
  const int r = comm().rank(), n = comm().size();
  // (2, 3): rank r holds r+1 everywhere, and r*10 + j in row 1.
  auto make = [&] {
    auto t = torch::full({2, 3}, static_cast<float>(r + 1));
    t[1] = torch::arange(3).to(torch::kFloat) + 10.0f * r;
    return t;
  };
  const float sum_r1 = n * (n + 1) / 2.0f;
  auto t = make();
  comm().all_reduce(t, ReduceOp::kSum);
  EXPECT_TRUE(t[0].equal(torch::full({3}, sum_r1)));
  EXPECT_TRUE(t[1].allclose(torch::arange(3).to(torch::kFloat) * n + 10.0f * n * (n - 1) / 2));

  t = make();
  comm().all_reduce(t, ReduceOp::kAvg);
  EXPECT_TRUE(t[0].allclose(torch::full({3}, sum_r1 / n)));

  t = make();
  comm().all_reduce(t, ReduceOp::kMax);
  EXPECT_TRUE(t[0].equal(torch::full({3}, static_cast<float>(n))));
  t = make();
  comm().all_reduce(t, ReduceOp::kMin);
  EXPECT_TRUE(t[0].equal(torch::full({3}, 1.0f)));
}

TEST(Communicator, AllReduceOtherDtypesAndLayouts) {
  const int r = comm().rank(), n = comm().size();
  auto d = torch::full({5}, r + 0.5, torch::kDouble);
  comm().all_reduce(d);
  EXPECT_NEAR(d[0].item<double>(), n * (n - 1) / 2.0 + 0.5 * n, 1e-12);
  auto l = torch::full({2}, static_cast<int64_t>(1) << 40, torch::kLong) * (r + 1);
  comm().all_reduce(l);
  EXPECT_EQ(l[1].item<int64_t>(), (static_cast<int64_t>(1) << 40) * n * (n + 1) / 2);
  auto b = torch::full({4}, r + 1.0, torch::kBFloat16);
  comm().all_reduce(b);
  EXPECT_EQ(b[0].item<float>(), n * (n + 1) / 2.0f);
  // A non-contiguous view is reduced in place too.
  auto base = torch::full({3, 4}, static_cast<float>(r + 1));
  auto column = base.select(1, 2);
  comm().all_reduce(column);
  EXPECT_FLOAT_EQ(base[1][2].item<float>(), n * (n + 1) / 2.0f);
  EXPECT_FLOAT_EQ(base[1][1].item<float>(), r + 1.0f);
}

TEST(Communicator, AsyncCollectivesCompleteInOrder) {
  const int n = comm().size();
  const uint64_t first = comm().issued();
  std::vector<torch::Tensor> ts;
  std::vector<WorkPtr> works;
  for (int k = 0; k < 6; ++k) {
    ts.push_back(torch::full({1000}, static_cast<float>(k)));
    works.push_back(comm().all_reduce_async(ts.back(), ReduceOp::kSum, "async " + std::to_string(k)));
  }
  for (int k = 0; k < 6; ++k) {
    EXPECT_EQ(works[k]->seq(), first + k);
    works[k]->wait();
    EXPECT_TRUE(works[k]->is_completed());
    EXPECT_TRUE(ts[k].equal(torch::full({1000}, static_cast<float>(k * n))));
  }
}

TEST(Communicator, BroadcastFromEveryRoot) {
  const int r = comm().rank(), n = comm().size();
  for (int root = 0; root < n; ++root) {
    auto t = torch::full({3, 2}, static_cast<float>(r * 100 + 7));
    comm().broadcast(t, root);
    EXPECT_TRUE(t.equal(torch::full({3, 2}, static_cast<float>(root * 100 + 7)))) << "root " << root;
    auto h = torch::full({2}, r + 0.25, torch::kHalf);
    comm().broadcast(h, root);
    EXPECT_EQ(h[0].item<float>(), root + 0.25f);
  }
  auto t = torch::zeros({1});
  EXPECT_THROW(comm().broadcast(t, n), CollectiveError);
}

TEST(Communicator, AllGatherStacksRanks) {
  const int r = comm().rank(), n = comm().size();
  auto mine = torch::tensor({static_cast<int64_t>(r), static_cast<int64_t>(r * r)});  // (2,)
  auto all = comm().all_gather(mine);                                                 // (n, 2)
  ASSERT_EQ(all.sizes(), (std::vector<int64_t>{n, 2}));
  for (int p = 0; p < n; ++p) {
    EXPECT_EQ(all[p][0].item<int64_t>(), p);
    EXPECT_EQ(all[p][1].item<int64_t>(), p * p);
  }
  comm().barrier();
}

TEST(Communicator, MpiRefusesCudaTensorsWithAMessage) {
  if (comm().size() == 1 || !torch::cuda::is_available()) GTEST_SKIP() << "needs MPI world > 1 and a GPU";
  auto t = torch::zeros({1}, torch::kCUDA);
  EXPECT_THROW(comm().all_reduce(t), CollectiveError);
}

// NCCL on CUDA tensors: needs a world of >= 2 ranks with a GPU each.
TEST(Communicator, NcclCollectives_CUDA) {
  auto& world = World::get();
  if (world.size() == 1 || !torch::cuda::is_available() ||
      static_cast<int>(torch::cuda::device_count()) < world.local_size())
    GTEST_SKIP() << "needs mpirun with one GPU per rank";
  const torch::Device device(torch::kCUDA, static_cast<c10::DeviceIndex>(world.local_rank()));
  CommunicatorOptions options;
  options.backend = "nccl";
  options.timeout_s = 60;
  auto nccl = world.new_communicator(options, device);
  ASSERT_EQ(nccl->backend(), "nccl");
  const int r = nccl->rank(), n = nccl->size();
  auto cuda = torch::TensorOptions().device(device);
  auto t = torch::full({1 << 20}, static_cast<float>(r + 1), cuda);
  auto work = nccl->all_reduce_async(t, ReduceOp::kSum, "nccl test");
  work->wait();  // orders the current stream; the read below is on it
  EXPECT_EQ(t[12345].item<float>(), n * (n + 1) / 2.0f);
  auto a = torch::full({8}, static_cast<float>(r + 1), cuda.dtype(torch::kBFloat16));
  nccl->all_reduce(a, ReduceOp::kAvg);
  EXPECT_FLOAT_EQ(a[0].item<float>(), (n + 1) / 2.0f);
  auto m = torch::full({3}, r, cuda.dtype(torch::kLong));
  nccl->all_reduce(m, ReduceOp::kMax);
  EXPECT_EQ(m[2].item<int64_t>(), n - 1);
  auto b = torch::full({5}, static_cast<float>(r * 10), cuda);
  nccl->broadcast(b, n - 1);
  EXPECT_EQ(b[4].item<float>(), (n - 1) * 10.0f);
  auto g = nccl->all_gather(torch::full({2}, static_cast<float>(r), cuda));  // (n, 2)
  for (int p = 0; p < n; ++p) EXPECT_EQ(g[p][1].item<float>(), static_cast<float>(p));
  EXPECT_TRUE(any_rank_flagged(*nccl, r == 0));
  nccl->barrier();
  auto cpu = torch::zeros({1});
  EXPECT_THROW(nccl->all_reduce(cpu), CollectiveError);
}

TEST(Signals, SigtermAndSigusr1SetTheStopFlag) {
  install_stop_handlers();
  clear_stop_request();
  EXPECT_FALSE(stop_requested());
  std::raise(SIGUSR1);
  EXPECT_TRUE(stop_requested());
  EXPECT_EQ(stop_signal(), SIGUSR1);
  std::raise(SIGUSR1);  // a repeated SIGUSR1 changes nothing
  EXPECT_EQ(stop_signal(), SIGUSR1);
  clear_stop_request();
  std::raise(SIGTERM);
  EXPECT_EQ(stop_signal(), SIGTERM);
  // scancel: slurmstepd's SIGTERM plus the one srun forwards. The second must not
  // kill the process before the checkpoint is written (it used to).
  std::raise(SIGTERM);
  EXPECT_EQ(stop_signal(), SIGTERM);
  EXPECT_EQ(sigterm_count(), 2);
  clear_stop_request();
  EXPECT_EQ(sigterm_count(), 0);
}

TEST(Signals, Sigusr1IsCaughtBeforeTheHandlersAreInstalled) {
  // A static initializer of launch/signals.cpp catches SIGUSR1 before main(): a
  // preemption signal during start-up (MPI_Init, data, model) is kept, not fatal.
  struct sigaction current {};
  ASSERT_EQ(sigaction(SIGUSR1, nullptr, &current), 0);
  EXPECT_NE(current.sa_handler, SIG_DFL);
  EXPECT_NE(current.sa_handler, SIG_IGN);
}

TEST(Signals, ThirdSigtermEndsTheProcess) {
  if (std::getenv("OMPI_COMM_WORLD_SIZE") != nullptr) GTEST_SKIP() << "forks: world size 1 only";
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  EXPECT_EXIT(
      {
        install_stop_handlers();
        clear_stop_request();
        std::raise(SIGTERM);
        std::raise(SIGTERM);
        if (!stop_requested()) std::_Exit(3);
        std::raise(SIGTERM);
        std::_Exit(4);  // not reached
      },
      ::testing::KilledBySignal(SIGTERM), "SIGTERM for the third time");
}

TEST(Signals, AnyRankFlaggedAgreesAcrossRanks) {
  const int r = comm().rank(), n = comm().size();
  EXPECT_FALSE(any_rank_flagged(comm(), false));
  EXPECT_TRUE(any_rank_flagged(comm(), r == n - 1));  // only the last rank saw the signal
  EXPECT_TRUE(any_rank_flagged(comm(), true));
}

TEST(RankZero, OnlyRankZeroRuns) {
  int calls = 0;
  rank_zero_only(comm(), [&] { ++calls; });
  rank_zero_only([&] { ++calls; });
  EXPECT_EQ(calls, comm().rank() == 0 ? 2 : 0);
  auto count = torch::full({1}, static_cast<float>(calls));
  comm().all_reduce(count);
  EXPECT_EQ(count.item<float>(), 2.0f);
}

TEST(RankZero, CheckedPropagatesRankZeroFailureToEveryRank) {
  EXPECT_NO_THROW(rank_zero_checked(comm(), [] {}));
  try {
    rank_zero_checked(comm(), [] { throw std::runtime_error("disk full"); });
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_TRUE(contains(e.what(), "disk full"));
    if (comm().rank() != 0) {
      EXPECT_TRUE(contains(e.what(), "rank 0 failed"));
    }
  }
  comm().barrier();  // still in step afterwards
}

#ifdef CHIMERA_STALL_PROBE
// Runs stall_probe under a real mpirun: rank 1 sleeps in compute while the
// others wait in all_reduce #1; with timeout_s = 3 they must abort the job,
// naming rank 1 and the collective, well before rank 1 wakes (60 s).
TEST(StalledRank, OthersAbortNamingTheLateRankAndCollective) {
  if (World::get().size() > 1 || std::getenv("OMPI_COMM_WORLD_SIZE")) GTEST_SKIP() << "runs its own mpirun";
  setenv("OMPI_ALLOW_RUN_AS_ROOT", "1", 0);
  setenv("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1", 0);
  setenv("OMPI_MCA_btl", "self,vader,tcp", 0);
  setenv("OMPI_MCA_btl_vader_single_copy_mechanism", "none", 0);
  const std::string command =
      std::string(CHIMERA_MPIEXEC) + " --oversubscribe -np 3 " + CHIMERA_STALL_PROBE + " 3 1 2>&1";
  const auto start = std::chrono::steady_clock::now();
  FILE* pipe = popen(command.c_str(), "r");
  ASSERT_NE(pipe, nullptr);
  std::string output;
  char buf[4096];
  while (size_t got = fread(buf, 1, sizeof(buf), pipe)) output.append(buf, got);
  const int status = pclose(pipe);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) != 0) << output;
  EXPECT_LT(seconds, 30.0) << output;
  EXPECT_TRUE(contains(output, "all_reduce #1")) << output;
  EXPECT_TRUE(contains(output, "did not complete within 3 s")) << output;
  EXPECT_TRUE(contains(output, "late rank(s): 1 (has not entered it")) << output;
  EXPECT_FALSE(contains(output, "rank 1: not stalled")) << output;
}
#endif

}  // namespace
}  // namespace chimera::launch
