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
  return distill_step(ctx, batch, batch.segment_ends, torch::Tensor()).components.at("rpe").item<double>();
}

TEST(DistillStep, RpeSumIsEachSamplesSumOverItsQueriesAveragedOverTheBatch) {
  // mean: (sum over the 6 valid queries) / 6; sum: (sum over them) / B = 2, so 3 times the mean.
  const double mean = rpe_of_one_step("mean"), sum = rpe_of_one_step("sum");
  ASSERT_GT(mean, 0);
  EXPECT_NEAR(sum / mean, 3.0, 1e-5);
}

}  // namespace
}  // namespace chimera::trainer
