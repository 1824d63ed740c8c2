// Save -> load restores weights, Adam state, RNG and the caller's blobs exactly:
// continuing from the restored state is bitwise identical to continuing the original.
#include <gtest/gtest.h>

#include "checkpoint_fixtures.h"
#include "checkpoints/checkpoint.h"
#include "checkpoints/checkpoint_store.h"
#include "checkpoints/checkpointer.h"
#include "checkpoints/durable_file.h"
#include "checkpoints/manifest.h"
#include "common/sha256.h"

namespace chimera::checkpoints::testing {
namespace {

void expect_same_params(TinyNet& a, TinyNet& b) {
  auto pa = module_tensors(*a), pb = module_tensors(*b);
  ASSERT_EQ(pa.size(), pb.size());
  for (size_t i = 0; i < pa.size(); ++i) {
    EXPECT_EQ(pa[i].first, pb[i].first);
    EXPECT_TRUE(torch::equal(pa[i].second, pb[i].second)) << pa[i].first;
  }
}

TEST(Base64, RoundTripsEveryLength) {
  for (int n = 0; n < 20; ++n) {
    std::string bytes;
    for (int i = 0; i < n; ++i) bytes += static_cast<char>((i * 37 + n) & 255);
    EXPECT_EQ(base64_decode(base64_encode(bytes)), bytes);
  }
  EXPECT_EQ(base64_encode("foobar"), "Zm9vYmFy");
  EXPECT_EQ(base64_encode("fo"), "Zm8=");
}

TEST(CheckpointRoundTrip, AdamContinuationIsBitwiseIdentical) {
  TempDir tmp;
  torch::manual_seed(0);
  TinyNet net;
  torch::optim::Adam opt(net->parameters(), torch::optim::AdamOptions(1e-2).betas({0.9, 0.99}).eps(1e-15));
  for (int i = 0; i < 3; ++i) train_step(net, opt);

  Checkpointer saver({tmp.path, 3, false, {}});
  saver.save(make_request(3, net, opt));
  for (int i = 0; i < 3; ++i) train_step(net, opt);  // the uninterrupted run

  // A "new process": different init, different optimizer options, scrambled RNG.
  torch::manual_seed(123);
  TinyNet restored;
  torch::optim::Adam restored_opt(restored->parameters(), torch::optim::AdamOptions(0.5));
  auto ckpt = CheckpointStore::resume(tmp.path, "auto");
  ASSERT_TRUE(ckpt.has_value());
  EXPECT_EQ(ckpt->step(), 3);
  ckpt->load_module("net", *restored);
  ckpt->load_optimizer("net", restored_opt);
  ckpt->require_world_size(1);
  RankState mine = ckpt->rank_state(0);
  mine.rng.restore();
  EXPECT_EQ(mine.blobs.at("sampler"), "position-3");
  EXPECT_EQ(ckpt->blob("teacher_cache_cursor"), "cursor-3");
  EXPECT_EQ(ckpt->tensor("scheduler").item<double>(), 3.0);
  EXPECT_EQ(restored->count.item<int64_t>(), 3);
  EXPECT_DOUBLE_EQ(static_cast<torch::optim::AdamOptions&>(restored_opt.param_groups()[0].options()).lr(), 1e-2);

  for (int i = 0; i < 3; ++i) train_step(restored, restored_opt);
  expect_same_params(net, restored);
  // Optimizer moments agree bitwise too.
  for (size_t i = 0; i < net->parameters().size(); ++i) {
    auto& s1 = static_cast<torch::optim::AdamParamState&>(
        *opt.state().at(net->parameters()[i].unsafeGetTensorImpl()));
    auto& s2 = static_cast<torch::optim::AdamParamState&>(
        *restored_opt.state().at(restored->parameters()[i].unsafeGetTensorImpl()));
    EXPECT_EQ(s1.step(), s2.step());
    EXPECT_TRUE(torch::equal(s1.exp_avg(), s2.exp_avg()));
    EXPECT_TRUE(torch::equal(s1.exp_avg_sq(), s2.exp_avg_sq()));
  }
}

TEST(CheckpointRoundTrip, RngDrawAfterRestoreEqualsDrawAfterSave) {
  TempDir tmp;
  torch::manual_seed(7);
  torch::randn({13});  // move the generator somewhere arbitrary
  TinyNet net;
  torch::optim::SGD opt(net->parameters(), 0.1);
  Checkpointer saver({tmp.path, 2, false, {}});
  saver.save(make_request(1, net, opt));
  const auto after_save = torch::randn({8});
  const auto after_save_int = torch::randint(0, 1000000, {4});

  torch::manual_seed(99);
  auto ckpt = Checkpoint::open(CheckpointStore::checkpoints_dir(tmp.path) / "step-000001");
  ckpt.rank_state(0).rng.restore();
  EXPECT_TRUE(torch::equal(torch::randn({8}), after_save));
  EXPECT_TRUE(torch::equal(torch::randint(0, 1000000, {4}), after_save_int));
  // The manifest keeps a copy of each rank's RNG state for inspection.
  EXPECT_EQ(ckpt.manifest().ranks.size(), 1u);
  EXPECT_EQ(base64_decode(ckpt.manifest().ranks[0].cpu_rng), tensor_to_blob(ckpt.rank_state(0).rng.cpu));
}

TEST(CheckpointRoundTrip, LayoutAndManifest) {
  TempDir tmp;
  save_simple(tmp.path, 42);
  const auto dir = CheckpointStore::checkpoints_dir(tmp.path);
  EXPECT_EQ(durable::read_file(dir / "latest"), "step-000042\n");
  for (const char* f : {"manifest.yaml", "manifest.sha256", "model-net.pt", "optim-net.pt", "extra.pt", "rank-00000.pt"}) {
    EXPECT_TRUE(fs::exists(dir / "step-000042" / f)) << f;
  }
  auto ckpt = Checkpoint::open(dir / "step-000042");
  const Manifest& m = ckpt.manifest();
  EXPECT_EQ(m.format_version, Manifest::kFormatVersion);
  EXPECT_EQ(m.step, 42);
  EXPECT_EQ(m.epoch, 4);
  EXPECT_EQ(m.world_size, 1);
  EXPECT_NE(m.config.find("batch_size: 8"), std::string::npos);
  ASSERT_EQ(m.modules.size(), 1u);
  EXPECT_EQ(m.modules[0].parameters, 3 * 4 + 4 + 4 * 2 + 2);
  EXPECT_EQ(m.modules[0].tensors, 5);
  EXPECT_EQ(m.modules[0].buffers, std::vector<std::string>{"count"});
  EXPECT_EQ(m.files.size(), 4u);  // model, optim, extra, rank-0
  for (const auto& f : m.files) EXPECT_EQ(f.sha256, common::Sha256::of_file(dir / "step-000042" / f.name)) << f.name;
  auto names = module_tensors(*TinyNet());
  auto stored = ckpt.module_tensors("net");
  ASSERT_EQ(stored.size(), names.size());
  for (size_t i = 0; i < names.size(); ++i) EXPECT_EQ(stored[i].first, names[i].first);
}

TEST(CheckpointRoundTrip, AsyncSaveSnapshotsStateAtTheCall) {
  TempDir tmp;
  torch::manual_seed(1);
  TinyNet net;
  torch::optim::Adam opt(net->parameters(), torch::optim::AdamOptions(1e-2));
  train_step(net, opt);
  TinyNet reference;
  {
    torch::NoGradGuard g;
    for (size_t i = 0; i < net->parameters().size(); ++i) reference->parameters()[i].copy_(net->parameters()[i]);
  }
  Checkpointer saver({tmp.path, 3, /*async=*/true, {}});
  saver.save(make_request(1, net, opt));
  EXPECT_TRUE(saver.in_flight());
  {
    torch::NoGradGuard g;
    for (auto& p : net->parameters()) p.fill_(7.0f);  // training goes on meanwhile
  }
  while (!saver.poll()) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  EXPECT_FALSE(saver.in_flight());
  ASSERT_TRUE(saver.last_published().has_value());
  TinyNet loaded;
  Checkpoint::open(*saver.last_published()).load_module("net", *loaded);
  for (size_t i = 0; i < reference->parameters().size(); ++i) {
    EXPECT_TRUE(torch::equal(loaded->parameters()[i], reference->parameters()[i]));
  }
  // A second async save publishes the first (if needed) before starting; wait() finishes it.
  saver.save(make_request(2, net, opt));
  saver.wait();
  auto latest = CheckpointStore::resume(tmp.path, "auto");
  ASSERT_TRUE(latest.has_value());
  EXPECT_EQ(latest->step(), 2);
  TinyNet sevens;
  latest->load_module("net", *sevens);
  EXPECT_EQ(sevens->fc->weight[0][0].item<float>(), 7.0f);
}

TEST(CheckpointRoundTrip, ResumeEmptySpecAndMissingRunAreFreshStarts) {
  TempDir tmp;
  EXPECT_FALSE(CheckpointStore::resume(tmp.path, "").has_value());
  EXPECT_FALSE(CheckpointStore::resume(tmp.path / "nothing-here", "auto").has_value());
  save_simple(tmp.path, 5);
  auto explicit_path = CheckpointStore::resume(tmp.path, (CheckpointStore::checkpoints_dir(tmp.path) / "step-000005").string());
  ASSERT_TRUE(explicit_path.has_value());
  EXPECT_EQ(explicit_path->step(), 5);
  EXPECT_THROW(CheckpointStore::resume(tmp.path, (tmp.path / "nope").string()), std::invalid_argument);
}

TEST(CheckpointRoundTrip, WorldSizeChangeIsRefusedWithAClearMessage) {
  TempDir tmp;
  save_simple(tmp.path, 5);
  auto ckpt = CheckpointStore::resume(tmp.path, "auto");
  try {
    ckpt->require_world_size(4);
    FAIL() << "expected a refusal";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("written by 1 ranks, this run has 4"), std::string::npos) << e.what();
  }
  EXPECT_THROW(ckpt->rank_state(1), std::invalid_argument);
}

}  // namespace
}  // namespace chimera::checkpoints::testing

namespace chimera::checkpoints::testing {
namespace {

TEST(Manifest, ConfigTextRoundTripsExactly) {
  for (const std::string& config : {std::string(""), std::string("a: 1"), std::string("a: 1\n\n\n"),
                                   std::string("  lead: x\ntrail: y   \n"), std::string("tab:\t1\n"),
                                   std::string("x: \"quoted\"\n# comment\nlist: [1, 2]\n")}) {
    Manifest m;
    m.config = config;
    m.ranks.resize(1);
    const Manifest back = Manifest::from_yaml(m.to_yaml(), "test");
    EXPECT_EQ(back.config, config) << m.to_yaml();
  }
}

}  // namespace
}  // namespace chimera::checkpoints::testing
