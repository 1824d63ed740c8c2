// models/train_flops.h against the matrix products a training forward actually runs (counted from
// the profiler's shapes, tests/models/measured_flops.h): a training sequence costs 3x its forward.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "models/encoder_pretrainer.h"
#include "models/train_flops.h"
#include "tests/models/measured_flops.h"
#include "tests/models/tiny_models.h"

namespace chimera::models {
namespace {

constexpr int64_t kSide = 28;  // tiny_vit_options: 28 px, 14 px patches

TEST(TrainFlops, StudentSequenceIsThreeTimesItsForwardAtEveryLength) {
  torch::manual_seed(0);
  StudentModel student(testing::tiny_student_options());
  torch::NoGradGuard no_grad;
  const int64_t queries = 2;
  for (const int64_t frames : {3, 6}) {
    const std::vector<int64_t> ends = {frames / 2, frames};  // two segments, decoded at their ends
    const auto images = torch::randn({1, frames, 3, kSide, kSide}), odometry = torch::randn({1, frames, 7});
    const auto goals = torch::randn({1, queries, 3, kSide, kSide});
    const double forward = testing::measured_matmul_flops([&] {
      const auto prepared = student->prepare_observations(student->encode_frames(images, odometry));
      auto memory = student->init_memory(1);
      size_t next = 0;
      for (int64_t t = 0; t < frames; ++t) {
        memory = student->update_prepared(memory, prepared.select(1, t));
        if (t + 1 == ends[next]) student->decode(memory, goals), ++next;
      }
    });
    EXPECT_GT(forward, 0);
    EXPECT_DOUBLE_EQ(student_train_flops(student->options, frames, 2, 2 * queries), 3 * forward) << "T = " << frames;
  }
}

TEST(TrainFlops, TeacherSequenceIsThreeTimesItsForwardAtEveryLength) {
  torch::manual_seed(0);
  TeacherModel teacher(testing::tiny_teacher_options());
  torch::NoGradGuard no_grad;
  const int64_t queries = 3;
  for (const int64_t frames : {4, 9}) {  // the transformer's cost grows faster than T: two lengths
    const auto images = torch::randn({1, frames, 3, kSide, kSide}), odometry = torch::randn({1, frames, 7});
    const auto goals = torch::randn({1, queries, 3, kSide, kSide});
    const auto mask = teacher->mim_mask(goals);
    const double forward = testing::measured_matmul_flops([&] {
      const auto memory = teacher->memory(teacher->encode_frames(images, odometry));
      teacher->decode(memory, goals);
      teacher->mim(memory, goals, mask);
    });
    EXPECT_GT(forward, 0);
    EXPECT_DOUBLE_EQ(teacher_train_flops(teacher->options, frames, queries), 3 * forward) << "T = " << frames;
  }
}

TEST(TrainFlops, EncoderPretrainingIsThreeTimesItsForward) {
  torch::manual_seed(0);
  EncoderPretrainer pretrainer(testing::tiny_vit_options());
  torch::NoGradGuard no_grad;
  const auto images = torch::randn({2, 3, kSide, kSide});
  const auto mask = torch::rand({2, pretrainer->vit_->options.num_patches()}) < 0.5;
  const double forward = testing::measured_matmul_flops([&] { pretrainer->forward(images, mask); });
  EXPECT_DOUBLE_EQ(2 * encoder_pretrain_flops(pretrainer->vit_->options), 3 * forward);
}

}  // namespace
}  // namespace chimera::models
