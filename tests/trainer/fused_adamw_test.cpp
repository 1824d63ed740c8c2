// FusedAdamW (trainer/fused_adamw.h): hand-checked first step, equivalence with
// torch::optim::AdamW over several steps and groups, checkpoint state shared both ways,
// and one ATen call per group instead of ops per parameter.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <sstream>

#include "trainer/bench/op_counter.h"
#include "trainer/fused_adamw.h"

namespace chimera::trainer {
namespace {

using torch::optim::AdamWOptions;

AdamWOptions paper_like(double lr, double wd) { return AdamWOptions(lr).betas({0.9, 0.99}).eps(1e-8).weight_decay(wd); }

TEST(FusedAdamW, FirstStepByHand) {
  // Step 1: m = 0.1 g, v = 0.01 g^2, bias-corrected m/sqrt(v) = sign(g): the update is lr.
  auto p = torch::ones({1}, torch::requires_grad());
  auto q = torch::ones({1}, torch::requires_grad());
  std::vector<torch::optim::OptimizerParamGroup> groups;
  groups.emplace_back(std::vector<torch::Tensor>{p}, std::make_unique<AdamWOptions>(paper_like(0.1, 0.0)));
  groups.emplace_back(std::vector<torch::Tensor>{q}, std::make_unique<AdamWOptions>(paper_like(0.1, 0.1)));
  FusedAdamW opt(std::move(groups), paper_like(0.1, 0.0));
  p.mutable_grad() = torch::full({1}, 0.5);
  q.mutable_grad() = torch::full({1}, -2.0);
  opt.step();
  EXPECT_NEAR(p.item<float>(), 0.9f, 1e-6);          // 1 - 0.1
  EXPECT_NEAR(q.item<float>(), 0.99f + 0.1f, 1e-6);  // 1 * (1 - 0.1 * 0.1) + 0.1
  const auto& s = static_cast<torch::optim::AdamWParamState&>(*opt.state().at(p.unsafeGetTensorImpl()));
  EXPECT_EQ(s.step(), 1);
  EXPECT_NEAR(s.exp_avg().item<float>(), 0.05f, 1e-7);
  EXPECT_NEAR(s.exp_avg_sq().item<float>(), 0.0025f, 1e-8);
}

// _fused_adamw_ itself leaves the version counters alone; the step bumps them, so that copies
// that follow the weights by version (the training rollout's bf16 weights) see every update.
TEST(FusedAdamW, StepBumpsTheVersionOfEveryUpdatedParameter) {
  auto p = torch::ones({3}, torch::requires_grad());
  auto q = torch::ones({2}, torch::requires_grad());
  FusedAdamW opt({p, q}, paper_like(0.1, 0.0));
  p.mutable_grad() = torch::ones({3});  // q has no gradient: not updated, not bumped
  const auto p_before = p._version(), q_before = q._version();
  opt.step();
  EXPECT_GT(p._version(), p_before);
  EXPECT_EQ(q._version(), q_before);
  EXPECT_NEAR(p[0].item<float>(), 0.9f, 1e-6);
}

struct Pair {
  std::vector<torch::Tensor> ours, theirs;
};

// The same random parameters twice, in a decayed group (matrices) and a not-decayed one.
template <typename Optimizer>
std::unique_ptr<Optimizer> make(const std::vector<torch::Tensor>& params) {
  std::vector<torch::Tensor> decayed, other;
  for (const auto& p : params) (p.dim() >= 2 ? decayed : other).push_back(p);
  std::vector<torch::optim::OptimizerParamGroup> groups;
  groups.emplace_back(decayed, std::make_unique<AdamWOptions>(paper_like(3e-3, 0.05)));
  groups.emplace_back(other, std::make_unique<AdamWOptions>(paper_like(3e-3, 0.0)));
  return std::make_unique<Optimizer>(std::move(groups), paper_like(3e-3, 0.05));
}

Pair twin_parameters() {
  torch::manual_seed(3);
  Pair pair;
  for (const auto& shape : std::vector<std::vector<int64_t>>{{16, 8}, {8}, {4, 4, 3}, {5}, {1}}) {
    auto p = torch::randn(shape);
    pair.ours.push_back(p.clone().requires_grad_());
    pair.theirs.push_back(p.clone().requires_grad_());
  }
  return pair;
}

void set_grads(Pair& pair, int step) {
  for (size_t i = 0; i < pair.ours.size(); ++i) {
    if (step == 2 && i == 1) {  // a parameter without a gradient this step: skipped by both
      pair.ours[i].mutable_grad() = torch::Tensor();
      pair.theirs[i].mutable_grad() = torch::Tensor();
      continue;
    }
    const auto g = torch::randn(pair.ours[i].sizes());
    pair.ours[i].mutable_grad() = g.clone();
    pair.theirs[i].mutable_grad() = g.clone();
  }
}

void expect_close(const Pair& pair, double tol) {
  for (size_t i = 0; i < pair.ours.size(); ++i) {
    EXPECT_TRUE(torch::allclose(pair.ours[i], pair.theirs[i], tol, tol)) << "parameter " << i << ": max diff "
        << (pair.ours[i] - pair.theirs[i]).abs().max().item<double>();
  }
}

// Steps [from, to) of both optimizers on the same gradients.
void step_both(Pair& pair, torch::optim::Optimizer& a, torch::optim::Optimizer& b, int from, int to) {
  for (int step = from; step < to; ++step) {
    set_grads(pair, step);
    a.step();
    b.step();
  }
}

TEST(FusedAdamW, MatchesTorchAdamWOverStepsAndGroups) {
  Pair pair = twin_parameters();
  auto ours = make<FusedAdamW>(pair.ours);
  auto theirs = make<torch::optim::AdamW>(pair.theirs);
  step_both(pair, *ours, *theirs, 0, 6);
  expect_close(pair, 1e-6);
  const auto steps_of = [](torch::optim::Optimizer& o, const torch::Tensor& p) {
    return static_cast<torch::optim::AdamWParamState&>(*o.state().at(p.unsafeGetTensorImpl())).step();
  };
  EXPECT_EQ(steps_of(*ours, pair.ours[0]), 6);
  EXPECT_EQ(steps_of(*ours, pair.ours[1]), 5);  // skipped once
  EXPECT_EQ(steps_of(*theirs, pair.theirs[1]), 5);
}

TEST(FusedAdamW, CheckpointStateMovesBothWaysWithTorchAdamW) {
  Pair pair = twin_parameters();
  auto ours = make<FusedAdamW>(pair.ours);
  auto theirs = make<torch::optim::AdamW>(pair.theirs);
  step_both(pair, *ours, *theirs, 0, 3);
  // Swap the optimizer states through the archive format checkpoints use.
  auto round_trip = [](const torch::optim::Optimizer& from, torch::optim::Optimizer& to) {
    torch::serialize::OutputArchive out;
    from.save(out);
    std::ostringstream bytes;
    out.save_to(bytes);
    torch::serialize::InputArchive in;
    std::istringstream read(bytes.str());
    in.load_from(read);
    to.load(in);
  };
  auto ours2 = make<FusedAdamW>(pair.theirs);       // continues the torch AdamW run
  auto theirs2 = make<torch::optim::AdamW>(pair.ours);  // continues the fused run
  round_trip(*theirs, *ours2);
  round_trip(*ours, *theirs2);
  step_both(pair, *ours2, *theirs2, 3, 6);  // ours2 continues pair.theirs, theirs2 pair.ours
  expect_close(pair, 1e-6);
}

// step_unless(found_inf = 1) leaves weights and moments as they were; after undo_last_step()
// the next step is the one a run that never saw the bad step takes. found_inf = 0 is step().
TEST(FusedAdamW, StepUnlessSkipsOnTheFlagAndUndoTakesTheCountBack) {
  Pair pair = twin_parameters();
  auto ours = make<FusedAdamW>(pair.ours);
  auto theirs = make<FusedAdamW>(pair.theirs);
  const auto fill_grads = [](std::vector<torch::Tensor>& ps, double fill) {
    for (auto& p : ps) p.mutable_grad() = torch::full(p.sizes(), fill);
  };
  fill_grads(pair.ours, 0.5), fill_grads(pair.theirs, 0.5);
  ours->step_unless(torch::zeros({}));
  theirs->step();
  expect_close(pair, 0.0);

  std::vector<torch::Tensor> before;
  for (const auto& p : pair.ours) before.push_back(p.detach().clone());
  const auto& state = static_cast<torch::optim::AdamWParamState&>(*ours->state().at(pair.ours[0].unsafeGetTensorImpl()));
  const auto moment = state.exp_avg().clone();
  fill_grads(pair.ours, std::nan(""));
  ours->step_unless(torch::ones({}));
  for (size_t i = 0; i < before.size(); ++i) EXPECT_TRUE(torch::equal(pair.ours[i], before[i])) << i;
  EXPECT_TRUE(torch::equal(state.exp_avg(), moment));
  EXPECT_EQ(state.step(), 2);  // advanced on the host ...
  ours->undo_last_step();
  EXPECT_EQ(state.step(), 1);  // ... and taken back

  fill_grads(pair.ours, -1.0), fill_grads(pair.theirs, -1.0);
  ours->step_unless(torch::zeros({}));
  theirs->step();
  expect_close(pair, 0.0);
  EXPECT_EQ(state.step(), 2);
}

TEST(FusedAdamW, OneCallPerGroupWhateverTheParameterCount) {
  std::vector<torch::Tensor> params;
  for (int i = 0; i < 40; ++i) params.push_back(torch::randn({i % 2 ? 8 : 4, 4}).requires_grad_());
  auto opt = make<FusedAdamW>(params);  // all rank 2: one non-empty group
  for (auto& p : params) p.mutable_grad() = torch::randn(p.sizes());
  opt->step();  // creates the state
  bench::OpCounter counter;
  opt->step();
  const auto counts = counter.counts();
  EXPECT_EQ(counts.top_names.at("aten::_fused_adamw_"), 1);
  EXPECT_LE(counts.top_level, 3) << counts.top_summary(5);  // the step tensor (full) and the kernel
}

}  // namespace
}  // namespace chimera::trainer
