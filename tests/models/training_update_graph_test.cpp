// models/training_update_graph.h: the training rollout's update as one node per step (forward F,
// backward = recompute + vjp G, parameter gradients accumulated and handed to autograd by a sink
// node) gives the gradients
// of plain autograd through the model's own updates — every parameter of the student, the
// observations and the learned M_0 — on CPU (the eager bodies) for every memory kind; on CUDA
// the captured graphs give what the same bodies give eagerly, in fp32 and in bf16.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <map>
#include <optional>
#include <string>

#include "models/training_update_graph.h"
#include "tests/models/cuda_test_util.h"
#include "tests/models/tiny_models.h"

namespace chimera::models {
namespace {

using Grads = std::map<std::string, torch::Tensor>;

// A two-piece rollout (memory detached between the pieces, one backward each, as distill_step
// does) of T steps over observations `obs` (B, T, obs_dim), decoding at each piece end.
// `rollout` null = the model's own update_prepared. Returns every gradient, obs' included.
struct RolloutResult {
  Grads grads;
  torch::Tensor final_memory;
};

RolloutResult run_rollout(StudentModel& s, const torch::Tensor& obs_in, const torch::Tensor& goals,
                          TrainingRollout* rollout) {
  s->zero_grad(/*set_to_none=*/true);
  auto obs = obs_in.clone().requires_grad_(true);
  const int64_t t_len = obs.size(1), half = t_len / 2;
  auto m = s->init_memory(obs.size(0));
  for (const auto& [start, end] : {std::pair<int64_t, int64_t>{0, half}, {half, t_len}}) {
    const auto prepared = s->prepare_observations(obs.narrow(1, start, end - start));
    for (int64_t t = 0; t < end - start; ++t) {
      m = rollout ? rollout->update(m, prepared.select(1, t)) : s->update_prepared(m, prepared.select(1, t));
    }
    const auto loss = s->decode(m, goals).square().mean() + 0.1 * m.square().mean();
    loss.backward();
    m = m.detach();
  }
  RolloutResult r;
  for (const auto& p : s->named_parameters()) {
    if (p.value().grad().defined()) r.grads[p.key()] = p.value().grad().clone();
  }
  r.grads["<obs>"] = obs.grad().clone();
  r.final_memory = m;
  return r;
}

void expect_same_grads(const Grads& expected, const Grads& actual, double rtol, double atol) {
  ASSERT_EQ(expected.size(), actual.size());
  for (const auto& [name, g] : expected) {
    ASSERT_TRUE(actual.count(name)) << name;
    const auto& a = actual.at(name);
    EXPECT_TRUE(torch::allclose(a, g, rtol, atol))
        << name << ": max |diff| " << (a - g).abs().max().item<double>() << ", max |g| " << g.abs().max().item<double>();
  }
}

TEST(TrainingUpdateGraph, EagerBodiesGiveAutogradGradientsForEveryKind) {
  for (const auto& kind : student_memory_kinds()) {
    SCOPED_TRACE(kind);
    torch::manual_seed(7);
    StudentModel s(testing::tiny_student_options(kind));
    const auto obs = torch::randn({2, 6, s->options.memory.obs_dim});
    const auto goals = torch::randn({2, 3, 3, 28, 28});
    const auto expected = run_rollout(s, obs, goals, nullptr);
    TrainingRollout rollout(s, torch::kCPU, /*bf16=*/false);
    EXPECT_FALSE(rollout.graphed());
    const auto actual = run_rollout(s, obs, goals, &rollout);
    EXPECT_FALSE(rollout.graphed());
    EXPECT_TRUE(torch::allclose(actual.final_memory, expected.final_memory, 1e-5, 1e-6));
    // Every memory parameter got its gradient (through the sink).
    for (const auto& p : s->memory_->named_parameters()) {
      EXPECT_TRUE(actual.grads.count("memory." + p.key())) << p.key();
    }
    expect_same_grads(expected.grads, actual.grads, 1e-4, 1e-6);
  }
}

TEST(TrainingUpdateGraph, EachBackwardAddsItsOwnGradientsToExistingOnes) {
  torch::manual_seed(8);
  StudentModel s(testing::tiny_student_options());
  const auto obs = torch::randn({2, 4, s->options.memory.obs_dim});
  const auto goals = torch::randn({2, 3, 3, 28, 28});
  const auto once = run_rollout(s, obs, goals, nullptr);
  TrainingRollout rollout(s, torch::kCPU, false);
  // A rollout whose gradients land on top of existing ones (gradient accumulation).
  run_rollout(s, obs, goals, &rollout);
  const auto prepared = s->prepare_observations(obs.narrow(1, 0, 2));
  auto m = s->init_memory(2);
  for (int64_t t = 0; t < 2; ++t) m = rollout.update(m, prepared.select(1, t));
  s->decode(m, goals).square().mean().backward();
  const torch::Tensor weight = s->memory_->named_parameters()["correction.weight"];
  const auto before = once.grads.at("memory.correction.weight");
  const auto extra = weight.grad() - before;
  // The extra gradient is that of the short rollout alone.
  s->zero_grad(true);
  const auto prepared2 = s->prepare_observations(obs.narrow(1, 0, 2));
  auto m2 = s->init_memory(2);
  for (int64_t t = 0; t < 2; ++t) m2 = s->update_prepared(m2, prepared2.select(1, t));
  s->decode(m2, goals).square().mean().backward();
  EXPECT_TRUE(torch::allclose(extra, weight.grad(), 1e-4, 1e-6));
}

TEST(TrainingUpdateGraph, WithoutGradItOnlyRunsTheForward) {
  torch::manual_seed(9);
  StudentModel s(testing::tiny_student_options());
  TrainingRollout rollout(s, torch::kCPU, false);
  const auto p = torch::randn({3, s->options.memory.obs_dim});
  torch::NoGradGuard no_grad;
  const auto m0 = s->init_memory(3);
  const auto m1 = rollout.update(m0, s->prepare_observations(p.unsqueeze(1)).select(1, 0));
  EXPECT_FALSE(m1.requires_grad());
  EXPECT_TRUE(torch::allclose(m1, s->update(m0, p), 1e-5, 1e-6));
}

TEST(TrainingUpdateGraph, RejectsAnotherBatchShape) {
  StudentModel s(testing::tiny_student_options());
  torch::NoGradGuard no_grad;
  const auto p = s->prepare_observations(torch::randn({3, 1, s->options.memory.obs_dim})).select(1, 0);
  TrainingUpdateGraph g(s, {.batch = 2}, torch::kCPU, s->init_memory(2), p.narrow(0, 0, 2));
  try {
    g.update(s->init_memory(3), p);
    FAIL() << "no exception";
  } catch (const c10::Error& e) {
    EXPECT_NE(std::string(e.what()).find("TrainingUpdateGraph::update"), std::string::npos) << e.what();
  }
}

// CUDA: the captured graphs replay what the same bodies compute eagerly.
void graph_equals_eager(bool bf16, double rtol, double atol) {
  const torch::Device cuda(torch::kCUDA);
  for (const std::string kind : {"kinaema", "gru"}) {
    SCOPED_TRACE(kind);
    torch::manual_seed(10);
    StudentModel s(testing::tiny_student_options(kind));
    s->to(cuda);
    const auto obs = torch::randn({4, 6, s->options.memory.obs_dim}, cuda);
    const auto goals = torch::randn({4, 3, 3, 28, 28}, cuda);
    std::optional<testing::Bf16> autocast;
    if (bf16) autocast.emplace();
    TrainingRollout eager(s, cuda, bf16, /*use_graph=*/false);
    const auto expected = run_rollout(s, obs, goals, &eager);
    TrainingRollout graphed(s, cuda, bf16, /*use_graph=*/true);
    const auto actual = run_rollout(s, obs, goals, &graphed);
    EXPECT_TRUE(graphed.graphed());
    EXPECT_FALSE(eager.graphed());
    EXPECT_TRUE(torch::allclose(actual.final_memory, expected.final_memory, rtol, atol));
    expect_same_grads(expected.grads, actual.grads, rtol, atol);
    if (bf16) {
      // Which side is off when the two disagree (an H200 run, 2026-12-20, had them ~5 % apart
      // while the graph matched autocast on the fp32 masters to 1e-3): both against the masters.
      TrainingRollout masters(s, cuda, true, /*use_graph=*/false, /*bf16_weights=*/false);
      const auto reference = run_rollout(s, obs, goals, &masters);
      {
        SCOPED_TRACE("eager bodies on the bf16 copy vs autocast on the masters");
        expect_same_grads(reference.grads, expected.grads, rtol, atol);
      }
      {
        SCOPED_TRACE("graph on the bf16 copy vs autocast on the masters");
        expect_same_grads(reference.grads, actual.grads, rtol, atol);
      }
    }
    // And a second step through the same graphs (replay after the optimizer changed the weights).
    {
      torch::NoGradGuard no_grad;
      for (auto& p : s->parameters()) p.mul_(0.99);
    }
    expect_same_grads(run_rollout(s, obs, goals, &eager).grads, run_rollout(s, obs, goals, &graphed).grads, rtol,
                      atol);
  }
}

// The bf16 weight copy computes what autocast computes on the fp32 masters (the same bf16
// operands), also after the masters changed in place: by ops that bump their version counters
// and by writes that do not (at::_fused_adamw_, the optimizer's kernel, is one; .data() writes
// stand for it here): each backward starts from a fresh copy.
TEST(TrainingUpdateGraph, Bf16WeightCopyEqualsAutocastOnMasterWeights_CUDA) {
  SKIP_WITHOUT_CUDA();
  const torch::Device cuda(torch::kCUDA);
  torch::manual_seed(11);
  StudentModel s(testing::tiny_student_options());
  s->to(cuda);
  const auto obs = torch::randn({4, 6, s->options.memory.obs_dim}, cuda);
  const auto goals = torch::randn({4, 3, 3, 28, 28}, cuda);
  testing::Bf16 autocast;
  TrainingRollout masters(s, cuda, /*bf16=*/true, /*use_graph=*/false, /*bf16_weights=*/false);
  TrainingRollout copy(s, cuda, true, /*use_graph=*/true, /*bf16_weights=*/true);
  auto cpu_rng = [] { return at::globalContext().defaultGenerator(c10::Device(c10::DeviceType::CPU)).get_state(); };
  torch::Tensor previous;
  for (int round = 0; round < 3; ++round) {
    SCOPED_TRACE(round);
    const auto expected = run_rollout(s, obs, goals, &masters);
    if (previous.defined()) {  // the weights moved enough to tell a stale copy from a fresh one
      ASSERT_FALSE(torch::allclose(expected.final_memory, previous, 1e-2, 1e-3));
    }
    previous = expected.final_memory;
    const auto rng_before = cpu_rng();
    const auto actual = run_rollout(s, obs, goals, &copy);  // round 0 builds the copy and the graphs
    EXPECT_TRUE(torch::equal(cpu_rng(), rng_before)) << "making the weight copy moved the CPU generator";
    EXPECT_TRUE(torch::allclose(actual.final_memory, expected.final_memory, 1e-3, 1e-5));
    expect_same_grads(expected.grads, actual.grads, 1e-3, 1e-5);
    torch::NoGradGuard no_grad;
    for (auto& p : s->parameters()) {
      const auto step = 0.05 * torch::randn_like(p);
      if (round == 0) p.add_(step);         // bumps p's version counter
      else p.data().add_(step);             // does not
    }
  }
}

TEST(TrainingUpdateGraph, GraphEqualsEagerFp32_CUDA) {
  SKIP_WITHOUT_CUDA();
  graph_equals_eager(false, 1e-4, 1e-6);
}

TEST(TrainingUpdateGraph, GraphEqualsEagerBf16_CUDA) {
  SKIP_WITHOUT_CUDA();
  graph_equals_eager(true, 2e-2, 1e-4);
}

}  // namespace
}  // namespace chimera::models
