// A save killed at any point leaves the previous checkpoint valid and `auto`
// picks it; damaged checkpoints are refused with a message naming the file or
// parameter; `auto` skips a damaged newest checkpoint and falls back.
#include <gtest/gtest.h>
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <thread>

#include "checkpoint_fixtures.h"
#include "checkpoints/checkpoint.h"
#include "checkpoints/checkpoint_store.h"
#include "checkpoints/checkpointer.h"
#include "checkpoints/durable_file.h"

namespace chimera::checkpoints::testing {
namespace {

// The helper side of the kill tests: this same test binary, re-executed with
// CHIMERA_CKPT_HELPER_RUN set, saves and hangs at CHIMERA_CKPT_HELPER_STAGE
// (or, with stage "loop", saves forever) until the parent kills it with SIGKILL.
TEST(CheckpointKillHelper, SaveThenHang) {
  const char* run = std::getenv("CHIMERA_CKPT_HELPER_RUN");
  const char* stage = std::getenv("CHIMERA_CKPT_HELPER_STAGE");
  if (!run || !stage) GTEST_SKIP() << "helper for the kill -9 tests (runs only when they start it)";
  const fs::path run_dir = run;
  const std::string target = stage;
  torch::manual_seed(3);
  TinyNet net(target == "loop" ? 256 : 4);
  torch::optim::Adam opt(net->parameters(), torch::optim::AdamOptions(1e-2));
  CheckpointerOptions options{run_dir, 1, false, {}};
  options.on_stage = [&](const std::string& s) {
    if (s == "published") std::ofstream(run_dir / "published-once") << "1";
    if (s != target) return;
    std::ofstream(run_dir / "stage-reached") << s;
    for (;;) std::this_thread::sleep_for(std::chrono::seconds(1));
  };
  Checkpointer saver(options);
  for (int64_t step = 20;; ++step) {
    train_step(net, opt);
    saver.save(make_request(step, net, opt));
    if (target != "loop") break;
  }
  FAIL() << "stage " << target << " never reached";
}

// Starts the helper; returns its pid.
pid_t spawn_helper(const fs::path& run_dir, const std::string& stage) {
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::setenv("CHIMERA_CKPT_HELPER_RUN", run_dir.c_str(), 1);
    ::setenv("CHIMERA_CKPT_HELPER_STAGE", stage.c_str(), 1);
    ::execl("/proc/self/exe", "checkpoint-kill-helper", "--gtest_filter=CheckpointKillHelper.SaveThenHang",
            static_cast<char*>(nullptr));
    ::_exit(127);
  }
  return pid;
}

bool wait_for_file(const fs::path& file, pid_t pid) {
  for (int i = 0; i < 6000; ++i) {
    if (fs::exists(file)) return true;
    int status = 0;
    if (::waitpid(pid, &status, WNOHANG) == pid) return false;  // helper died early
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return false;
}

void kill_and_reap(pid_t pid) {
  ::kill(pid, SIGKILL);
  int status = 0;
  ::waitpid(pid, &status, 0);
}

class KilledDuringSave : public ::testing::TestWithParam<std::string> {};

TEST_P(KilledDuringSave, PreviousCheckpointStaysValidAndAutoPicksIt) {
  TempDir tmp;
  save_simple(tmp.path, 10, /*keep=*/1);  // the previous checkpoint (keep=1: retention would delete it)
  const pid_t pid = spawn_helper(tmp.path, GetParam());
  ASSERT_TRUE(wait_for_file(tmp.path / "stage-reached", pid)) << "helper did not reach " << GetParam();
  kill_and_reap(pid);

  const auto dir = CheckpointStore::checkpoints_dir(tmp.path);
  EXPECT_EQ(durable::read_file(dir / "latest"), "step-000010\n");
  std::vector<std::string> warnings;
  auto ckpt = CheckpointStore::resume(tmp.path, "auto", [&](const std::string& w) { warnings.push_back(w); });
  ASSERT_TRUE(ckpt.has_value());
  EXPECT_EQ(ckpt->step(), 10);
  EXPECT_TRUE(ckpt->verify_error().empty());
  EXPECT_TRUE(warnings.empty());
  // The next save cleans up after the killed one and publishes normally.
  save_simple(tmp.path, 30, /*keep=*/1);
  for (const auto& entry : fs::directory_iterator(dir)) {
    EXPECT_NE(entry.path().filename().string().rfind(".tmp-", 0), 0u) << entry.path();
  }
  EXPECT_EQ(CheckpointStore::resume(tmp.path, "auto")->step(), 30);
}

// Before its files are written, after, after the manifest, after the rename (before `latest`).
INSTANTIATE_TEST_SUITE_P(Stages, KilledDuringSave, ::testing::Values("staged", "written", "manifest", "renamed"));

TEST(KilledDuringSave, AtRandomMomentsAutoAlwaysFindsAValidCheckpoint) {
  for (int trial = 0; trial < 4; ++trial) {
    TempDir tmp;
    const pid_t pid = spawn_helper(tmp.path, "loop");
    ASSERT_TRUE(wait_for_file(tmp.path / "published-once", pid));
    std::this_thread::sleep_for(std::chrono::milliseconds(15 + 37 * trial));
    kill_and_reap(pid);
    auto ckpt = CheckpointStore::resume(tmp.path, "auto");
    ASSERT_TRUE(ckpt.has_value()) << "trial " << trial;
    EXPECT_GE(ckpt->step(), 20);
    TinyNet net(256);
    ckpt->load_module("net", *net);
  }
}

// --- Refusals -----------------------------------------------------------------

fs::path step_dir(const fs::path& run, int64_t step) {
  return CheckpointStore::checkpoints_dir(run) / Checkpointer::step_name(step);
}

void expect_refused(const fs::path& dir, const std::string& needle) {
  try {
    Checkpoint::open(dir);
    ADD_FAILURE() << "expected " << dir << " to be refused (" << needle << ")";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
  }
}

TEST(CheckpointRefusal, TruncatedFile) {
  TempDir tmp;
  save_simple(tmp.path, 10);
  const auto file = step_dir(tmp.path, 10) / "model-net.pt";
  ASSERT_EQ(::truncate(file.c_str(), static_cast<off_t>(fs::file_size(file) / 2)), 0);
  expect_refused(step_dir(tmp.path, 10), "model-net.pt: truncated");
}

TEST(CheckpointRefusal, FlippedByte) {
  TempDir tmp;
  save_simple(tmp.path, 10);
  flip_byte(step_dir(tmp.path, 10) / "optim-net.pt", 100);
  expect_refused(step_dir(tmp.path, 10), "optim-net.pt: sha256 mismatch");
}

TEST(CheckpointRefusal, FlippedByteInTheManifest) {
  TempDir tmp;
  save_simple(tmp.path, 10);
  flip_byte(step_dir(tmp.path, 10) / "manifest.yaml", 30);
  expect_refused(step_dir(tmp.path, 10), "manifest.yaml: sha256 mismatch");
}

TEST(CheckpointRefusal, MissingFile) {
  TempDir tmp;
  save_simple(tmp.path, 10);
  fs::remove(step_dir(tmp.path, 10) / "rank-00000.pt");
  expect_refused(step_dir(tmp.path, 10), "rank-00000.pt: missing file");
  fs::remove(step_dir(tmp.path, 10) / "manifest.yaml");
  expect_refused(step_dir(tmp.path, 10), "manifest.yaml: missing");
}

TEST(CheckpointRefusal, ArchitectureMismatchNamesTheParameter) {
  TempDir tmp;
  save_simple(tmp.path, 10, 3, 0, /*hidden=*/4);
  auto ckpt = Checkpoint::open(step_dir(tmp.path, 10));
  TinyNet wider(5);
  try {
    ckpt.load_module("net", *wider);
    FAIL() << "expected a refusal";
  } catch (const std::invalid_argument& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("architecture mismatch"), std::string::npos) << what;
    EXPECT_NE(what.find("'fc.weight' has shape [4, 3] in the checkpoint, [5, 3] in the model"), std::string::npos)
        << what;
  }
  // A module with an extra parameter.
  struct Extra : TinyNetImpl {
    Extra() { register_parameter("extra", torch::zeros({2})); }
  } extra;
  try {
    ckpt.load_module("net", extra);
    FAIL() << "expected a refusal";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("'extra' is in the model but not in the checkpoint"), std::string::npos)
        << e.what();
  }
  EXPECT_THROW(ckpt.load_module("teacher", *wider), std::invalid_argument);
}

TEST(CheckpointRefusal, AutoSkipsACorruptNewestAndFallsBack) {
  TempDir tmp;
  save_simple(tmp.path, 10);
  save_simple(tmp.path, 20);
  save_simple(tmp.path, 30);
  flip_byte(step_dir(tmp.path, 30) / "model-net.pt", 200);   // `latest` is corrupt
  fs::remove(step_dir(tmp.path, 20) / "extra.pt");           // and so is the one before
  std::vector<std::string> warnings;
  auto ckpt = CheckpointStore::resume(tmp.path, "auto", [&](const std::string& w) { warnings.push_back(w); });
  ASSERT_TRUE(ckpt.has_value());
  EXPECT_EQ(ckpt->step(), 10);
  ASSERT_EQ(warnings.size(), 2u);
  EXPECT_NE(warnings[0].find("model-net.pt: sha256 mismatch"), std::string::npos) << warnings[0];
  EXPECT_NE(warnings[1].find("extra.pt: missing file"), std::string::npos) << warnings[1];
  // Nothing valid left: refuse rather than silently start from scratch.
  flip_byte(step_dir(tmp.path, 10) / "rank-00000.pt", 50);
  EXPECT_THROW(CheckpointStore::resume(tmp.path, "auto", [](const std::string&) {}), std::invalid_argument);
}

TEST(CheckpointRefusal, ExplicitCorruptPathIsRefusedNotReplaced) {
  TempDir tmp;
  save_simple(tmp.path, 10);
  save_simple(tmp.path, 20);
  flip_byte(step_dir(tmp.path, 20) / "model-net.pt", 10);
  EXPECT_THROW(CheckpointStore::resume(tmp.path, step_dir(tmp.path, 20).string()), std::invalid_argument);
}

TEST(CheckpointRefusal, OptimizerOfAnotherShapeIsRefused) {
  TempDir tmp;
  save_simple(tmp.path, 10);
  auto ckpt = Checkpoint::open(step_dir(tmp.path, 10));
  auto w = torch::zeros({3}, torch::requires_grad());
  torch::optim::Adam other({w}, torch::optim::AdamOptions(1e-3));
  EXPECT_THROW(ckpt.load_optimizer("net", other), std::invalid_argument);
}

}  // namespace
}  // namespace chimera::checkpoints::testing
