// `chimera checkpoint info|diff|export` run as a user would (the real binary),
// on checkpoints written here. Also writes the fixtures of
// tests/python/test_checkpoint_cli.py (CheckpointCliFixtures.Write).
#include <gtest/gtest.h>

#include <cstdlib>

#include "checkpoint_fixtures.h"
#include "checkpoints/checkpoint.h"
#include "checkpoints/checkpoint_info.h"
#include "checkpoints/checkpoint_store.h"
#include "checkpoints/checkpointer.h"

namespace chimera::checkpoints::testing {
namespace {

// run-a: TinyNet(4) after one Adam step, saved at step 10 (and 5 before it);
// run-b: the same weights with fc.weight[1][2] moved by exactly +0.25;
// run-c: TinyNet(5), another architecture.
void write_cli_fixtures(const fs::path& root) {
  auto save = [&](const fs::path& run, int64_t step, int64_t hidden, float value) {
    torch::manual_seed(0);
    TinyNet net(hidden);
    torch::optim::Adam opt(net->parameters(), torch::optim::AdamOptions(1e-2));
    train_step(net, opt);
    {
      torch::NoGradGuard g;
      net->fc->weight[1][2].fill_(value);  // exact values so the diff is exactly 0.25
    }
    Checkpointer saver({run, 3, false, {}});
    saver.save(make_request(step, net, opt));
  };
  save(root / "run-a", 5, 4, 0.5f);
  save(root / "run-a", 10, 4, 0.5f);
  save(root / "run-b", 10, 4, 0.75f);
  save(root / "run-c", 10, 5, 0.5f);
}

TEST(CheckpointCliFixtures, Write) {
  const char* dir = std::getenv("CHIMERA_CKPT_FIXTURE_DIR");
  if (!dir) GTEST_SKIP() << "writes the pytest fixtures when CHIMERA_CKPT_FIXTURE_DIR is set";
  write_cli_fixtures(dir);
}

class CheckpointCli : public ::testing::Test {
 protected:
  void SetUp() override { write_cli_fixtures(tmp_.path); }
  fs::path ckpt(const std::string& run, int64_t step = 10) const {
    return CheckpointStore::checkpoints_dir(tmp_.path / run) / Checkpointer::step_name(step);
  }
  static std::pair<int, std::string> chimera(const std::string& args) {
    return run_command(std::string(CHIMERA_BINARY) + " checkpoint " + args);
  }
  TempDir tmp_{"ckpt-cli"};
};

TEST_F(CheckpointCli, InfoShowsStepEpochParametersValidity) {
  auto [rc, out] = chimera("info " + ckpt("run-a").string());
  EXPECT_EQ(rc, 0) << out;
  EXPECT_NE(out.find("valid: yes"), std::string::npos) << out;
  EXPECT_NE(out.find("step: 10"), std::string::npos) << out;
  EXPECT_NE(out.find("epoch: 1"), std::string::npos) << out;
  EXPECT_NE(out.find("parameters: 26"), std::string::npos) << out;
  EXPECT_NE(out.find("train.batch_size: 8"), std::string::npos) << out;
  // A run folder resolves to its latest valid checkpoint.
  auto [rc2, out2] = chimera("info --json " + (tmp_.path / "run-a").string());
  EXPECT_EQ(rc2, 0) << out2;
  EXPECT_NE(out2.find("\"step\": 10"), std::string::npos) << out2;
  EXPECT_NE(out2.find("\"valid\": true"), std::string::npos) << out2;
}

TEST_F(CheckpointCli, InfoOfACorruptCheckpointExits2NamingTheFile) {
  flip_byte(ckpt("run-a") / "model-net.pt", 64);
  auto [rc, out] = chimera("info " + ckpt("run-a").string());
  EXPECT_EQ(rc, 2) << out;
  EXPECT_NE(out.find("model-net.pt: sha256 mismatch"), std::string::npos) << out;
  auto [rc2, out2] = chimera("info " + (tmp_.path / "nowhere").string());
  EXPECT_EQ(rc2, 2) << out2;
}

TEST_F(CheckpointCli, DiffIsZeroForIdenticalAndThePerturbationOtherwise) {
  auto [rc, out] = chimera("diff " + ckpt("run-a").string() + " " + ckpt("run-a").string());
  EXPECT_EQ(rc, 0) << out;
  EXPECT_NE(out.find("max_abs_diff: 0\n"), std::string::npos) << out;
  auto [rc2, out2] = chimera("diff --per-tensor " + ckpt("run-a").string() + " " + ckpt("run-b").string());
  EXPECT_EQ(rc2, 0) << out2;
  EXPECT_NE(out2.find("max_abs_diff: 0.25\n"), std::string::npos) << out2;
  EXPECT_NE(out2.find("net/fc.weight [4, 3] 0.25\n"), std::string::npos) << out2;
  EXPECT_NE(out2.find("net/fc.bias [4] 0\n"), std::string::npos) << out2;
}

TEST_F(CheckpointCli, DiffOfDifferentArchitecturesExits2NamingTheTensor) {
  auto [rc, out] = chimera("diff " + ckpt("run-a").string() + " " + ckpt("run-c").string());
  EXPECT_EQ(rc, 2) << out;
  EXPECT_NE(out.find("'net/fc.weight' has shape [4, 3] in A, [5, 3] in B"), std::string::npos) << out;
}

TEST_F(CheckpointCli, ExportWritesAnHdf5File) {
  const fs::path out_file = tmp_.path / "weights.h5";
  auto [rc, out] = chimera("export " + ckpt("run-a").string() + " " + out_file.string());
  EXPECT_EQ(rc, 0) << out;
  EXPECT_NE(out.find("exported 5 tensors"), std::string::npos) << out;
  EXPECT_TRUE(fs::exists(out_file));
  auto [rc2, out2] = chimera("export " + (tmp_.path / "nowhere").string() + " " + out_file.string());
  EXPECT_EQ(rc2, 2) << out2;
}

TEST(CheckpointInfo, TextAndJsonFromTheLibrary) {
  TempDir tmp;
  save_simple(tmp.path, 3);
  auto info = CheckpointInfo::inspect(CheckpointStore::checkpoints_dir(tmp.path) / "step-000003");
  EXPECT_TRUE(info.valid);
  EXPECT_EQ(info.parameters, 26);
  EXPECT_NE(info.to_json().find("\"config\": \"train:\\n  steps: 100"), std::string::npos) << info.to_json();
}

}  // namespace
}  // namespace chimera::checkpoints::testing
