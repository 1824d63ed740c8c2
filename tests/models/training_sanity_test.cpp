// Training sanity: tiny student and tiny teacher each overfit one fixed batch (loss / 10).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cstdlib>
#include <iostream>

#include "models/losses.h"
#include "tests/models/tiny_models.h"

namespace chimera::models {
namespace {

struct Batch {
  torch::Tensor images, odometry, goals, target;
};

constexpr int kSteps = 300;
constexpr double kLr = 3e-3;

// Linear learning-rate decay to 0 over kSteps: lets the L1 losses settle instead of hovering.
void set_lr(torch::optim::AdamW& opt, int step) {
  for (auto& group : opt.param_groups()) {
    static_cast<torch::optim::AdamWOptions&>(group.options()).lr(kLr * (1.0 - static_cast<double>(step) / kSteps));
  }
}

Batch fixed_batch() {
  torch::manual_seed(123);
  Batch b;
  b.images = torch::randn({2, 6, 3, 28, 28});
  b.odometry = torch::randn({2, 6, 7}) * 0.1;
  b.goals = torch::randn({2, 2, 3, 28, 28});
  b.target = torch::randn({2, 2, 12});
  return b;
}

TEST(TrainingSanity, TinyStudentOverfitsOneBatch) {
  const Batch b = fixed_batch();
  torch::manual_seed(0);
  StudentModel s(testing::tiny_student_options());
  auto teacher_target = torch::randn({2, 4, 32}) * 0.1;  // stands in for B̃
  torch::optim::AdamW opt(s->parameters(), torch::optim::AdamWOptions(kLr).weight_decay(0.0));
  double first = 0, last = 0;
  for (int step = 0; step < kSteps; ++step) {
    set_lr(opt, step);
    auto obs = s->encode_frames(b.images, b.odometry);
    auto m = s->init_memory(2);
    torch::Tensor dist = torch::zeros({});
    for (int t = 0; t < 6; ++t) {
      m = s->update(m, obs.select(1, t));
      if (t == 2 || t == 5) dist = dist + distillation_loss(m, teacher_target);
    }
    auto loss = rpe_loss(s->decode(m, b.goals), b.target) + 0.001 * dist;
    opt.zero_grad();
    loss.backward();
    opt.step();
    if (step == 0) first = loss.item<double>();
    last = loss.item<double>();
    if (std::getenv("CHIMERA_TEST_VERBOSE") && step % 50 == 0) std::cerr << step << " " << last << "\n";
  }
  EXPECT_LT(last, first / 10.0) << "first " << first << " last " << last;
}

TEST(TrainingSanity, TinyTeacherOverfitsOneBatch) {
  const Batch b = fixed_batch();
  torch::manual_seed(0);
  TeacherModel t(testing::tiny_teacher_options());
  auto mask = torch::tensor({1, 0, 1, 0, 0, 1, 1, 0, 1, 1, 0, 0, 0, 1, 0, 1}, torch::kBool).view({2, 2, 4});
  auto lengths = torch::tensor({6, 4});
  torch::optim::AdamW opt(t->parameters(), torch::optim::AdamWOptions(kLr).weight_decay(0.0));
  double first = 0, last = 0;
  for (int step = 0; step < kSteps; ++step) {
    set_lr(opt, step);
    auto mem = t->memory(t->encode_frames(b.images, b.odometry), lengths);
    auto loss = rpe_loss(t->decode(mem, b.goals), b.target) + mim_loss(t->mim(mem, b.goals, mask), b.goals, mask, 14);
    opt.zero_grad();
    loss.backward();
    opt.step();
    if (step == 0) first = loss.item<double>();
    last = loss.item<double>();
    if (std::getenv("CHIMERA_TEST_VERBOSE") && step % 50 == 0) std::cerr << step << " " << last << "\n";
  }
  EXPECT_LT(last, first / 10.0) << "first " << first << " last " << last;
}

}  // namespace
}  // namespace chimera::models
