// One distillation step's L_RPE under distill.rpe_reduction (trainer/distill_stage.h).
#include <gtest/gtest.h>

#include "launch/local_communicator.h"
#include "trainer/bench/random_steps.h"
#include "trainer/config/config.h"
#include "trainer/distill_stage.h"
#include "trainer/model_factory.h"

namespace chimera::trainer {
namespace {

// B = 2 samples, one segment of T frames, Q = 4 query slots: sample 0 has 4 valid queries,
// sample 1 has 2 (the rest padding).
data::Batch batch_with_padding(int64_t T, int64_t S) {
  torch::manual_seed(3);
  data::Batch batch = bench::synthetic_batch(2, T, {T}, S, 4);
  batch.queries[0].valid[1].narrow(0, 2, 2).fill_(false);
  return batch;
}

double rpe_of_one_step(const std::string& reduction) {
  const auto config = config::load_config(std::string(CHIMERA_SOURCE_DIR) + "/configs/tiny.yaml",
                                          {"distill.rpe_reduction=" + reduction, "train.graph_rollout=off"});
  torch::manual_seed(1);
  auto student = make_student(config, /*load_weights=*/false);
  launch::LocalCommunicator comm;
  DistillStepContext ctx{student, &config, torch::kCPU, 0.0, nullptr, &comm, nullptr};
  const auto batch = batch_with_padding(6, config.data.image_size);
  return distill_step(ctx, batch, torch::Tensor()).components.at("rpe").item<double>();
}

TEST(DistillStep, RpeSumIsEachSamplesSumOverItsQueriesAveragedOverTheBatch) {
  // mean: (sum over the 6 valid queries) / 6; sum: (sum over them) / B = 2, so 3 times the mean.
  const double mean = rpe_of_one_step("mean"), sum = rpe_of_one_step("sum");
  ASSERT_GT(mean, 0);
  EXPECT_NEAR(sum / mean, 3.0, 1e-5);
}

// The paper's query layout: at end e every frame 0..e-1 is an observed query (frame_index set),
// followed by `alts` alternative views. B = 2, T = 8, ends {4, 8}.
data::Batch batch_of_frame_queries(int64_t S, int64_t alts) {
  torch::manual_seed(5);
  const std::vector<int64_t> ends{4, 8};
  data::Batch batch = bench::synthetic_batch(2, 8, ends, S, 1);
  for (size_t n = 0; n < ends.size(); ++n) {
    const int64_t e = ends[n], q = e + alts;
    data::QuerySet& qs = batch.queries[n];
    qs.images = torch::cat({batch.rgb.narrow(1, 0, e), torch::randint(0, 256, {2, alts, S, S, 3}, torch::kUInt8)}, 1);
    qs.frame_index = torch::cat({torch::arange(e).expand({2, e}), torch::full({2, alts}, -1L)}, 1);
    qs.is_alt = qs.frame_index.lt(0);
    qs.valid = torch::ones({2, q}, torch::kBool);
    qs.translation = torch::randn({2, q, 3});
    qs.rotation = torch::eye(3).expand({2, q, 3, 3}).clone();
  }
  return batch;
}

struct StepResult {
  double loss;
  std::vector<torch::Tensor> grads;
};

StepResult step_and_grads(const data::Batch& batch, double weight) {
  const auto config = config::load_config(std::string(CHIMERA_SOURCE_DIR) + "/configs/tiny.yaml",
                                          {"train.graph_rollout=off", "distill.rpe_reduction=sum"});
  torch::manual_seed(1);
  auto student = make_student(config, /*load_weights=*/false);
  launch::LocalCommunicator comm;
  DistillStepContext ctx{student, &config, torch::kCPU, weight, nullptr, &comm, nullptr};
  torch::Tensor targets;
  if (weight > 0) {
    torch::manual_seed(9);
    const auto slots = student->distill_memory(student->init_memory(2));
    targets = torch::randn({2, 2, slots.size(1), slots.size(2)});
  }
  StepResult out{distill_step(ctx, batch, targets).loss.item<double>(), {}};
  for (const auto& p : student->parameters())
    out.grads.push_back(p.grad().defined() ? p.grad().clone() : torch::Tensor());
  return out;
}

TEST(DistillStep, ObservedFramesShareOneGoalEncodingWithTheSameLossAndGradients) {
  const auto config = config::load_config(std::string(CHIMERA_SOURCE_DIR) + "/configs/tiny.yaml", {});
  const int64_t S = config.data.image_size;
  const data::Batch shared = batch_of_frame_queries(S, 2);
  // The same queries, their frame indices unknown: every query image is encoded per end.
  data::Batch per_query = shared;
  for (auto& q : per_query.queries) q.frame_index = torch::full_like(q.frame_index, -1);
  ASSERT_TRUE(shares_frame_goal_encoding(shared, 0));  // 4 + 8 frame queries > T = 8
  ASSERT_FALSE(shares_frame_goal_encoding(per_query, 0));
  EXPECT_FALSE(shares_frame_goal_encoding(shared, 4));  // detached inside a segment: not shared
  for (double weight : {0.0, 0.5}) {                    // Kinaema and Chimera (L_dist through the memory)
    const StepResult a = step_and_grads(shared, weight), b = step_and_grads(per_query, weight);
    EXPECT_NEAR(a.loss, b.loss, 1e-5 * std::abs(b.loss)) << "weight " << weight;
    ASSERT_EQ(a.grads.size(), b.grads.size());
    int64_t compared = 0;
    for (size_t i = 0; i < a.grads.size(); ++i) {
      ASSERT_EQ(a.grads[i].defined(), b.grads[i].defined()) << i;
      if (!a.grads[i].defined()) continue;
      EXPECT_TRUE(torch::allclose(a.grads[i], b.grads[i], 1e-4, 1e-6))
          << "parameter " << i << " max |diff| " << (a.grads[i] - b.grads[i]).abs().max().item<double>();
      compared += a.grads[i].abs().sum().item<double>() > 0;
    }
    EXPECT_GT(compared, 10);  // the goal encoder's gradients among them, non-zero
  }
  // Only frames as queries (no alternative view) take the gather alone.
  const data::Batch frames_only = batch_of_frame_queries(S, 0);
  data::Batch frames_per_query = frames_only;
  for (auto& q : frames_per_query.queries) q.frame_index = torch::full_like(q.frame_index, -1);
  EXPECT_NEAR(step_and_grads(frames_only, 0).loss, step_and_grads(frames_per_query, 0).loss, 1e-5);
}

}  // namespace
}  // namespace chimera::trainer
