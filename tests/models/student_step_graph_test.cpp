// models/student_step_graph.h: the graphed recurrent step equals the eager one (CUDA), and the
// CPU fallback equals the model's own update/decode calls.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "models/student_step_graph.h"
#include "tests/models/cuda_test_util.h"
#include "tests/models/tiny_models.h"

namespace chimera::models {
namespace {

// M_0..M_T and the decoded poses of the plain loop.
struct Reference {
  std::vector<torch::Tensor> memories, poses;
};

Reference eager_loop(StudentModel& s, const torch::Tensor& images, const torch::Tensor& odom, const torch::Tensor& goals) {
  torch::NoGradGuard no_grad;
  Reference r;
  auto m = s->init_memory(images.size(0));
  r.memories.push_back(m);
  for (int64_t t = 0; t < images.size(1); ++t) {
    m = s->update(m, s->obs_encoder_->forward(images.select(1, t), odom.select(1, t)));
    r.memories.push_back(m);
    r.poses.push_back(s->decode(m, goals));
  }
  return r;
}

TEST(StudentStepGraph, CpuFallbackEqualsModelCalls) {
  torch::manual_seed(3);
  StudentModel s(testing::tiny_student_options());
  const auto images = torch::randn({2, 5, 3, 28, 28}), odom = torch::randn({2, 5, 7});
  const auto goals = torch::randn({2, 3, 3, 28, 28});
  const auto expected = eager_loop(s, images, odom, goals);
  StudentStepGraphOptions o;
  o.batch = 2;
  o.encode_frame = true;
  o.queries = 3;
  StudentStepGraph step(s, o, torch::kCPU);
  EXPECT_FALSE(step.graphed());
  step.reset(s->init_memory(2));
  for (int64_t t = 0; t < 5; ++t) {
    const auto pose = step.step(images.select(1, t), odom.select(1, t), goals).clone();
    EXPECT_TRUE(torch::allclose(pose, expected.poses[t], 1e-5, 1e-6)) << "step " << t;
    EXPECT_TRUE(torch::allclose(step.memory(), expected.memories[t + 1], 1e-5, 1e-6)) << "step " << t;
  }
}

TEST(StudentRollout, CpuTrajectoryEqualsUpdateLoop) {
  torch::manual_seed(4);
  StudentModel s(testing::tiny_student_options());
  const auto obs = torch::randn({3, 6, s->options.memory.obs_dim});
  StudentRollout rollout(s, torch::kCPU, /*bf16=*/false);
  const auto traj = rollout.run(obs, s->init_memory(3));
  ASSERT_EQ(traj.size(), 7u);
  torch::NoGradGuard no_grad;
  auto m = s->init_memory(3);
  EXPECT_TRUE(torch::equal(traj[0], m));
  for (int64_t t = 0; t < 6; ++t) {
    m = s->update(m, obs.select(1, t));
    EXPECT_TRUE(torch::allclose(traj[t + 1], m, 1e-5, 1e-6)) << "step " << t;
  }
  EXPECT_TRUE(torch::allclose(rollout.final_memory(obs, s->init_memory(3)), m, 1e-5, 1e-6));
  const auto sparse = rollout.run(obs, s->init_memory(3), /*keep_every=*/4);
  ASSERT_EQ(sparse.size(), 3u);  // M_0, M_4, M_6
  EXPECT_TRUE(torch::allclose(sparse[2], m, 1e-5, 1e-6));
}

// The CUDA tests' setup: a tiny student on the GPU, 6 steps of frames and odometry for batch 2,
// and a step that encodes the frame itself and decodes 3 goal images.
struct CudaSteps {
  StudentModel s{nullptr};
  torch::TensorOptions f = torch::TensorOptions().device(torch::kCUDA);
  torch::Tensor images, odom;
  explicit CudaSteps(uint64_t seed) {
    torch::manual_seed(seed);
    s = StudentModel(testing::tiny_student_options());
    s->to(torch::kCUDA);
    images = torch::randn({2, 6, 3, 28, 28}, f);
    odom = torch::randn({2, 6, 7}, f);
  }
  StudentStepGraphOptions options(bool bf16) const {
    StudentStepGraphOptions o;
    o.batch = 2;
    o.encode_frame = true;
    o.queries = 3;
    o.bf16 = bf16;
    return o;
  }
};

TEST(StudentStepGraph, GraphEqualsEager_CUDA) {
  SKIP_WITHOUT_CUDA();
  CudaSteps c(5);
  auto& [s, f, images, odom] = c;
  const auto goals = torch::randn({2, 3, 3, 28, 28}, f);
  for (bool bf16 : {false, true}) {
    auto o = c.options(bf16);
    StudentStepGraph graphed(s, o, torch::kCUDA);
    o.use_graph = false;
    StudentStepGraph eager(s, o, torch::kCUDA);
    ASSERT_TRUE(graphed.graphed());
    ASSERT_FALSE(eager.graphed());
    graphed.reset(s->init_memory(2));
    eager.reset(s->init_memory(2));
    for (int64_t t = 0; t < 6; ++t) {
      const auto a = graphed.step(images.select(1, t), odom.select(1, t), goals).clone();
      const auto b = eager.step(images.select(1, t), odom.select(1, t), goals).clone();
      // Same kernels on the same inputs: equal up to nondeterministic reductions.
      EXPECT_TRUE(torch::allclose(a.to(torch::kFloat), b.to(torch::kFloat), 1e-4, 1e-5)) << "bf16 " << bf16 << " step " << t;
      EXPECT_TRUE(torch::allclose(graphed.memory().to(torch::kFloat), eager.memory().to(torch::kFloat), 1e-4, 1e-5));
    }
    if (!bf16) {
      // fp32: also equal to the model's own calls.
      const auto expected = eager_loop(s, images, odom, goals);
      EXPECT_TRUE(torch::allclose(graphed.memory(), expected.memories.back(), 1e-4, 1e-5));
    }
  }
}

// The goals encoded on a second stream (a parallel branch of the graph) give what the plain
// graph gives, eagerly and graphed: the join orders the decode after both branches.
TEST(StudentStepGraph, OverlappedGoalEncodingEqualsThePlainStep_CUDA) {
  SKIP_WITHOUT_CUDA();
  CudaSteps c(6);
  auto& [s, f, images, odom] = c;
  for (bool graph : {false, true}) {
    auto o = c.options(/*bf16=*/true);
    o.use_graph = graph;
    StudentStepGraph plain(s, o, torch::kCUDA);
    o.overlap_goals = true;
    StudentStepGraph overlapped(s, o, torch::kCUDA, plain.runner());
    ASSERT_EQ(overlapped.graphed(), graph);
    plain.reset(s->init_memory(2));
    overlapped.reset(s->init_memory(2));
    for (int64_t t = 0; t < 6; ++t) {
      const auto goals = torch::randn({2, 3, 3, 28, 28}, f);  // new goals every step: a stale branch would show
      const auto a = overlapped.step(images.select(1, t), odom.select(1, t), goals).clone();
      const auto b = plain.step(images.select(1, t), odom.select(1, t), goals).clone();
      EXPECT_TRUE(torch::allclose(a.to(torch::kFloat), b.to(torch::kFloat), 1e-3, 1e-5)) << "graph " << graph << " step " << t;
    }
  }
}

TEST(StudentRollout, GraphedTrajectoryEqualsUpdateLoop_CUDA) {
  SKIP_WITHOUT_CUDA();
  torch::manual_seed(6);
  StudentModel s(testing::tiny_student_options());
  s->to(torch::kCUDA);
  const auto obs = torch::randn({2, 10, s->options.memory.obs_dim}, torch::kCUDA);
  StudentRollout rollout(s, torch::kCUDA, /*bf16=*/false);
  const auto traj = rollout.run(obs, s->init_memory(2));
  const auto again = rollout.run(obs, s->init_memory(2));  // the cached graph, replayed from a reset
  torch::NoGradGuard no_grad;
  auto m = s->init_memory(2);
  for (int64_t t = 0; t < 10; ++t) {
    m = s->update(m, obs.select(1, t));
    EXPECT_TRUE(torch::allclose(traj[t + 1], m, 1e-4, 1e-5)) << "step " << t;
    EXPECT_TRUE(torch::equal(traj[t + 1], again[t + 1])) << "step " << t;
  }
}

}  // namespace
}  // namespace chimera::models
