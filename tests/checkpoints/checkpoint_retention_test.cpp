// Retention keeps exactly K complete checkpoints; the collective protocol with
// several ranks (simulated by threads): each rank's state lands in its own file,
// a failure on one rank fails the save on every rank without a hang.
#include <gtest/gtest.h>

#include <thread>

#include "checkpoint_fixtures.h"
#include "checkpoints/checkpoint.h"
#include "checkpoints/checkpoint_store.h"
#include "checkpoints/checkpointer.h"
#include "checkpoints/durable_file.h"

namespace chimera::checkpoints::testing {
namespace {

std::vector<int64_t> steps_on_disk(const fs::path& run) {
  std::vector<int64_t> steps;
  for (const auto& e : CheckpointStore::list(CheckpointStore::checkpoints_dir(run))) steps.push_back(e.step);
  return steps;
}

TEST(CheckpointRetention, KeepsExactlyKComplete) {
  TempDir tmp;
  torch::manual_seed(0);
  TinyNet net;
  torch::optim::Adam opt(net->parameters(), torch::optim::AdamOptions(1e-2));
  Checkpointer saver({tmp.path, 3, false, {}});
  for (int64_t step = 1; step <= 7; ++step) {
    train_step(net, opt);
    saver.save(make_request(step * 100, net, opt));
    const auto steps = steps_on_disk(tmp.path);
    EXPECT_EQ(steps.size(), static_cast<size_t>(std::min<int64_t>(step, 3))) << "after step " << step;
  }
  EXPECT_EQ(steps_on_disk(tmp.path), (std::vector<int64_t>{500, 600, 700}));
  // Every folder left is complete, nothing half-deleted or temporary remains.
  size_t entries = 0;
  for (const auto& e : fs::directory_iterator(CheckpointStore::checkpoints_dir(tmp.path))) {
    ++entries;
    if (e.is_directory()) {
      EXPECT_TRUE(Checkpoint::open(e.path()).verify_error().empty()) << e.path();
    }
  }
  EXPECT_EQ(entries, 4u);  // 3 checkpoints + latest
}

TEST(CheckpointRetention, KeepOneAndResavingTheSameStepReplacesIt) {
  TempDir tmp;
  save_simple(tmp.path, 5, 1, /*seed=*/0);
  save_simple(tmp.path, 5, 1, /*seed=*/1);  // e.g. a rerun from an older checkpoint
  EXPECT_EQ(steps_on_disk(tmp.path), std::vector<int64_t>{5});
  torch::manual_seed(1);
  TinyNet expected;
  TinyNet loaded;
  CheckpointStore::resume(tmp.path, "auto")->load_module("net", *loaded);
  EXPECT_FALSE(torch::equal(loaded->fc->weight, expected->fc->weight));  // trained one step since init
  EXPECT_EQ(loaded->count.item<int64_t>(), 1);
}

void run_ranks(int world, const std::function<void(int, Collective)>& body) {
  ThreadGroup group(world);
  std::vector<std::thread> threads;
  for (int r = 0; r < world; ++r) threads.emplace_back([&, r] { body(r, group.collective(r)); });
  for (auto& t : threads) t.join();
}

class MultiRank : public ::testing::TestWithParam<bool> {};  // param: async

TEST_P(MultiRank, EveryRankContributesItsOwnState) {
  TempDir tmp;
  constexpr int kWorld = 3;
  torch::manual_seed(0);
  TinyNet net;
  torch::optim::Adam opt(net->parameters(), torch::optim::AdamOptions(1e-2));
  train_step(net, opt);
  std::vector<std::string> errors(kWorld);
  run_ranks(kWorld, [&](int rank, Collective collective) {
    try {
      Checkpointer saver({tmp.path, 2, GetParam(), {}}, collective);
      for (int64_t step = 1; step <= 3; ++step) {
        SaveRequest r;
        r.step = step;
        r.config = "train: {steps: 3}\n";
        if (rank == 0) {
          r.modules = {{"net", net.get()}};
          r.optimizers = {{"net", &opt}};
        }
        r.rank_blobs["sampler"] = "rank" + std::to_string(rank) + "-step" + std::to_string(step);
        r.rank_tensors["cursor"] = torch::tensor({rank * 10 + step});
        saver.save(r);
        if (GetParam()) saver.poll();
      }
      saver.wait();
    } catch (const std::exception& e) {
      errors[rank] = e.what();
    }
  });
  for (int r = 0; r < kWorld; ++r) EXPECT_EQ(errors[r], "") << "rank " << r;
  EXPECT_EQ(steps_on_disk(tmp.path), (std::vector<int64_t>{2, 3}));
  auto ckpt = CheckpointStore::resume(tmp.path, "auto");
  ASSERT_TRUE(ckpt.has_value());
  EXPECT_EQ(ckpt->step(), 3);
  EXPECT_EQ(ckpt->world_size(), kWorld);
  ckpt->require_world_size(kWorld);
  for (int r = 0; r < kWorld; ++r) {
    const RankState s = ckpt->rank_state(r);
    EXPECT_EQ(s.blobs.at("sampler"), "rank" + std::to_string(r) + "-step3");
    EXPECT_EQ(s.tensors.at("cursor").item<int64_t>(), r * 10 + 3);
    EXPECT_TRUE(s.rng.cpu.defined());
  }
  EXPECT_EQ(ckpt->manifest().ranks.size(), static_cast<size_t>(kWorld));
}

INSTANTIATE_TEST_SUITE_P(SyncAndAsync, MultiRank, ::testing::Values(false, true));

TEST(MultiRankFailure, OneRankFailingFailsEveryRankAndKeepsThePrevious) {
  TempDir tmp;
  constexpr int kWorld = 3;
  torch::manual_seed(0);
  TinyNet net;
  torch::optim::SGD opt(net->parameters(), 0.1);
  std::vector<std::string> errors(kWorld);
  run_ranks(kWorld, [&](int rank, Collective collective) {
    Checkpointer saver({tmp.path, 2, false, {}}, collective);
    SaveRequest good;
    good.step = 1;
    if (rank == 0) good.modules = {{"net", net.get()}};
    saver.save(good);
    SaveRequest bad = good;
    bad.step = 2;
    if (rank == 0) bad.modules = {{"not a file name", net.get()}};
    try {
      saver.save(bad);
    } catch (const std::runtime_error& e) {
      errors[rank] = e.what();
    }
  });
  EXPECT_NE(errors[0].find("rank 0 failed writing its files"), std::string::npos) << errors[0];
  EXPECT_NE(errors[0].find("not a file name"), std::string::npos) << errors[0];
  for (int r = 1; r < kWorld; ++r) EXPECT_NE(errors[r].find("another rank failed"), std::string::npos) << errors[r];
  EXPECT_EQ(CheckpointStore::resume(tmp.path, "auto")->step(), 1);
}

}  // namespace
}  // namespace chimera::checkpoints::testing
