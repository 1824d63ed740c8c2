// TrainingSession::run (trainer/training_session.h) in process, on a 2-input linear model and
// the same batch every step: a step whose loss is NaN is skipped on the device — the run then
// ends exactly where a run without that step ends (weights and AdamW step counts, which the
// host takes back once it reads the skip flag one step later) — and max_bad_steps bad steps
// in a row stop the run with the documented error.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <filesystem>
#include <set>
#include <string>

#include "../checkpoints/checkpoint_fixtures.h"
#include "trainer/config/config.h"
#include "trainer/host_readback.h"
#include "trainer/training_session.h"

namespace chimera::trainer {
namespace {

struct RunResult {
  torch::Tensor weight, bias;
  std::vector<torch::Tensor> weight_at_step;  // weight when each step began
};

// `steps` optimizer steps (constant learning rate); the loss of every step in `nan_steps` is NaN.
RunResult train(const std::string& name, int64_t steps, const std::set<int64_t>& nan_steps,
               const std::string& device = "cpu") {
  const auto config = config::load_config(std::string(CHIMERA_SOURCE_DIR) + "/configs/tiny.yaml",
                                          {"train.device=" + device, "optim.lr=0.05", "optim.min_lr=0.05",
                                           "optim.warmup_epochs=0", "train.max_bad_steps=2",
                                           "checkpoint.every_steps=1000", "monitoring.enabled=false"});
  torch::manual_seed(7);
  torch::nn::Linear model(2, 1);
  const torch::Device on(device);
  model->to(on);
  const auto x = torch::tensor({{1.0f, 2.0f}, {-1.0f, 0.5f}, {0.0f, -3.0f}}).to(on);
  const auto y = torch::tensor({{1.0f}, {0.0f}, {2.0f}}).to(on);
  const checkpoints::testing::TempDir dir("training-session-" + name);  // removed when the run ends
  TrainingSession session(config, {"teacher", dir.path, /*train_episodes=*/3, /*epochs=*/1, steps}, *model,
                          "teacher");
  RunResult result;
  session.run([&](int64_t step) {
    result.weight_at_step.push_back(model->weight.detach().cpu().clone());
    auto loss = torch::mse_loss(model->forward(x), y);
    if (nan_steps.count(step)) loss = loss * std::nan("");
    loss.backward();
    StepOutput out;
    out.loss = loss.detach();
    out.sequences = 3;
    out.frames = 3;
    return out;
  });
  result.weight = model->weight.detach().cpu().clone();
  result.bias = model->bias.detach().cpu().clone();
  return result;
}

void expect_skipped_as_if_it_never_happened(const std::string& device) {
  const auto skipped = train("skipped-" + device, 5, {2}, device);
  const auto clean = train("clean-" + device, 4, {}, device);
  ASSERT_EQ(skipped.weight_at_step.size(), 5u);
  EXPECT_TRUE(torch::equal(skipped.weight_at_step[3], skipped.weight_at_step[2])) << "step 2 changed the weights";
  EXPECT_FALSE(torch::equal(skipped.weight_at_step[4], skipped.weight_at_step[3])) << "step 3 was not applied";
  // Same weights as 4 clean steps on the same batch: the skipped step left no trace, AdamW's
  // bias correction included (its step count was taken back).
  EXPECT_TRUE(torch::equal(skipped.weight, clean.weight)) << skipped.weight << clean.weight;
  EXPECT_TRUE(torch::equal(skipped.bias, clean.bias));
}

TEST(TrainingSession, ANonFiniteStepIsSkippedAsIfItNeverHappened) { expect_skipped_as_if_it_never_happened("cpu"); }

// On CUDA the skip flag and the numbers come back through pinned memory, a step late.
TEST(TrainingSession, ANonFiniteStepIsSkippedAsIfItNeverHappened_CUDA) {
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";
  expect_skipped_as_if_it_never_happened("cuda");
}

TEST(HostReadback, BringsACudaTensorToTheHost_CUDA) {
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";
  auto device_values = torch::arange(5, torch::TensorOptions().dtype(torch::kFloat64).device(torch::kCUDA));
  HostReadback readback(device_values);
  device_values.fill_(-1);  // later work on the stream does not reach the copy
  const auto& host = readback.values();
  EXPECT_TRUE(host.device().is_cpu());
  EXPECT_TRUE(host.is_pinned());
  EXPECT_TRUE(torch::equal(host, torch::arange(5, torch::kFloat64))) << host;
}

TEST(TrainingSession, TooManyNonFiniteStepsInARowStopTheRunNamingTheLastStep) {
  try {
    train("diverged", 6, {1, 2});
    FAIL() << "expected the run to stop";
  } catch (const std::runtime_error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("training diverged: 2 steps in a row"), std::string::npos) << what;
    EXPECT_NE(what.find("last at step 2"), std::string::npos) << what;
  }
}

// A parameter the loss does not reach turns NaN (no step is skipped: the loss stays finite): the
// checkpoint at the end is refused, naming it, instead of weights a resume would load.
TEST(TrainingSession, WeightsThatTurnedNonFiniteAreNeverCheckpointed) {
  const auto config = config::load_config(std::string(CHIMERA_SOURCE_DIR) + "/configs/tiny.yaml",
                                          {"train.device=cpu", "checkpoint.every_steps=1000", "monitoring.enabled=false"});
  struct Net : torch::nn::Module {
    torch::Tensor used = register_parameter("used", torch::ones({1}));
    torch::Tensor spare = register_parameter("spare", torch::ones({1}));
  } net;
  const checkpoints::testing::TempDir dir("training-session-nonfinite");
  TrainingSession session(config, {"teacher", dir.path, /*train_episodes=*/3, /*epochs=*/1, /*steps=*/2}, net, "teacher");
  try {
    session.run([&](int64_t step) {
      if (step == 1) {
        torch::NoGradGuard no_grad;
        net.spare.fill_(std::nan(""));
      }
      auto loss = (net.used * net.used).sum();
      loss.backward();
      StepOutput out;
      out.loss = loss.detach();
      out.sequences = out.frames = 1;
      return out;
    });
    FAIL() << "checkpointed non-finite weights";
  } catch (const std::runtime_error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("step 2: parameter spare holds non-finite values"), std::string::npos) << what;
  }
  for (const auto& entry : std::filesystem::recursive_directory_iterator(dir.path))
    EXPECT_EQ(entry.path().filename().string().rfind("step-", 0), std::string::npos) << entry.path();
}

}  // namespace
}  // namespace chimera::trainer
