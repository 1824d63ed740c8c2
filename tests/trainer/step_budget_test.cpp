// Step budget and the NaN/Inf guard.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "trainer/bad_step_guard.h"
#include "trainer/step_budget.h"

namespace chimera::trainer {
namespace {

TEST(StepBudget, EpochsOfCeiledBatches) {
  const auto budget = make_step_budget(/*episodes=*/10, /*global_batch=*/4, /*epochs=*/3, /*steps=*/0, 0.5);
  EXPECT_EQ(budget.steps_per_epoch, 3);  // ceil(10 / 4)
  EXPECT_EQ(budget.total_steps, 9);
  EXPECT_EQ(budget.warmup_steps, 2);  // round(0.5 * 3)
}

TEST(StepBudget, ExplicitStepsWinAndWarmupStaysBelowTotal) {
  const auto budget = make_step_budget(100, 8, 600, 5, 40);
  EXPECT_EQ(budget.total_steps, 5);
  EXPECT_EQ(budget.warmup_steps, 4);
  EXPECT_THROW(make_step_budget(0, 8, 1, 0, 0), std::runtime_error);
}

TEST(BadStepGuard, SkipsNonFiniteStepsAndStopsAfterTooManyInARow) {
  BadStepGuard guard(3);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  EXPECT_TRUE(guard.accept(1.0, 1.0, 0));
  EXPECT_FALSE(guard.accept(nan, 1.0, 1));
  EXPECT_FALSE(guard.accept(1.0, inf, 2));
  EXPECT_TRUE(guard.accept(1.0, 1.0, 3));  // resets the run of bad steps
  EXPECT_FALSE(guard.accept(nan, 1.0, 4));
  EXPECT_FALSE(guard.accept(nan, 1.0, 5));
  try {
    guard.accept(nan, nan, 6);
    FAIL() << "expected the guard to stop the run";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("3 steps in a row"), std::string::npos);
  }
  EXPECT_EQ(guard.total_bad(), 5);
}

}  // namespace
}  // namespace chimera::trainer
