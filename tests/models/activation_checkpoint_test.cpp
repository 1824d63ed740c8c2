// Activation checkpointing (models/activation_checkpoint.h): the recompute in backward gives the
// same losses and gradients as storing everything, for the utility itself, the chunked ViT, the
// teacher and a student distillation rollout; it keeps the forward's RNG and autocast state; and
// it stores less (counted with a CPU allocator that tracks live bytes).
//
// Tolerance (fp32, CPU): 1e-6 absolute + 1e-5 relative per element. The recompute runs exactly
// the same kernels on the same values, so where the batch is not split results are bitwise equal
// in practice; chunking the ViT batch (or a different kernel picked under no-grad vs grad) may
// change the summation order in a GEMM, i.e. a few ULPs (~1e-7 relative), never more.
#include <ATen/autocast_mode.h>
#include <c10/core/CPUAllocator.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <atomic>
#include <iostream>
#include <map>
#include <mutex>
#include <string>
#include <unordered_map>

#include "models/activation_checkpoint.h"
#include "models/losses.h"
#include "tests/models/cuda_test_util.h"
#include "tests/models/tiny_models.h"

namespace chimera::models {
namespace {

using testing::Bf16;

using GradMap = std::map<std::string, torch::Tensor>;

constexpr double kAtol = 1e-6, kRtol = 1e-5;

GradMap grads_of(torch::nn::Module& m) {
  GradMap out;
  for (const auto& p : m.named_parameters()) {
    if (p.value().grad().defined()) out[p.key()] = p.value().grad().clone();
  }
  return out;
}

void expect_same_grads(const GradMap& a, const GradMap& b, double atol = kAtol, double rtol = kRtol) {
  ASSERT_EQ(a.size(), b.size());
  for (const auto& [name, g] : a) {
    ASSERT_TRUE(b.count(name)) << name;
    EXPECT_TRUE(torch::allclose(g.to(torch::kFloat), b.at(name).to(torch::kFloat), rtol, atol))
        << name << ": max |diff| " << (g - b.at(name)).abs().max().item<double>();
  }
}

// ---- the utility ----------------------------------------------------------------------------

TEST(ActivationCheckpoint, SameValuesAndGradientsAsPlainAutograd) {
  torch::manual_seed(0);
  torch::nn::Linear lin(6, 6);
  const auto x0 = torch::randn({4, 6}), y0 = torch::randn({4, 6});
  auto fn = [&](const std::vector<torch::Tensor>& in) {
    auto h = torch::gelu(lin(in[0])) * in[0];
    return std::vector<torch::Tensor>{h + in[1], h.sum(1)};  // two outputs, both used
  };
  auto run = [&](bool ckpt) {
    lin->zero_grad();
    auto x = x0.clone().requires_grad_(true);
    auto y = y0.clone();  // an input that needs no gradient
    auto out = ckpt ? checkpoint(fn, {x, y}, lin->parameters()) : fn({x, y});
    auto loss = out[0].pow(2).sum() + out[1].sum();
    loss.backward();
    GradMap g = grads_of(*lin);
    g["x"] = x.grad().clone();
    return std::make_pair(loss.item<double>(), g);
  };
  const auto plain = run(false), ckpt = run(true);
  EXPECT_EQ(plain.first, ckpt.first);
  expect_same_grads(plain.second, ckpt.second, 0.0, 0.0);  // no batch split: bitwise equal
}

TEST(ActivationCheckpoint, OnlyParametersRequireGradAndOneOutputUnused) {
  torch::manual_seed(0);
  torch::nn::Linear lin(5, 3);
  const auto x = torch::randn({2, 5});
  auto fn = [&](const std::vector<torch::Tensor>& in) {
    auto h = lin(in[0]);
    return std::vector<torch::Tensor>{h.tanh(), h.sigmoid()};
  };
  lin->zero_grad();
  fn({x})[0].sum().backward();
  const GradMap plain = grads_of(*lin);
  lin->zero_grad();
  auto out = checkpoint(fn, {x}, lin->parameters());
  ASSERT_TRUE(out[0].requires_grad());
  out[0].sum().backward();  // out[1] gets no gradient
  expect_same_grads(plain, grads_of(*lin), 0.0, 0.0);
}

TEST(ActivationCheckpoint, WithoutGradModeItJustRuns) {
  torch::nn::Linear lin(3, 3);
  torch::NoGradGuard no_grad;
  auto out = checkpoint1([&](const std::vector<torch::Tensor>& in) { return lin(in[0]); }, {torch::randn({2, 3})},
                         lin->parameters());
  EXPECT_FALSE(out.requires_grad());
  EXPECT_FALSE(checkpoint_active({}, lin->parameters()));
}

// The recompute draws the same random numbers as the forward (dropout-like mask), and the RNG
// stream after backward is where it would be without the recompute.
TEST(ActivationCheckpoint, RecomputeReplaysTheForwardRngState) {
  auto fn = [](const std::vector<torch::Tensor>& in) {
    return in[0] * (torch::rand_like(in[0]) > 0.5).to(in[0].dtype());
  };
  torch::manual_seed(3);
  auto x = (torch::rand({64}) + 1.0).requires_grad_(true);
  auto y = checkpoint1(fn, {x}, {});
  y.sum().backward();
  const auto kept = (y != 0).to(torch::kFloat);
  EXPECT_TRUE(x.grad().equal(kept));  // d(sum y)/dx is the forward's mask exactly
  EXPECT_GT(kept.sum().item<double>(), 0);
  const auto next = torch::rand({4});

  torch::manual_seed(3);
  auto x2 = (torch::rand({64}) + 1.0).requires_grad_(true);
  auto y2 = fn({x2});
  y2.sum().backward();
  EXPECT_TRUE(y2.equal(y.detach()));
  EXPECT_TRUE(torch::rand({4}).equal(next));
}

// Backward runs after the autocast region has ended: the recompute must still run in bf16,
// exactly as the forward did (CPU autocast stands in for CUDA's here).
TEST(ActivationCheckpoint, RecomputeKeepsTheForwardAutocastState) {
  torch::manual_seed(0);
  torch::nn::Linear lin(8, 8);
  const auto x0 = torch::randn({4, 8});
  auto fn = [&](const std::vector<torch::Tensor>& in) { return lin(torch::relu(lin(in[0]))); };  // bf16 out
  auto run = [&](bool ckpt) {
    lin->zero_grad();
    auto x = x0.clone().requires_grad_(true);
    torch::Tensor y;
    at::autocast::set_autocast_enabled(c10::DeviceType::CPU, true);
    at::autocast::set_autocast_dtype(c10::DeviceType::CPU, at::kBFloat16);
    y = ckpt ? checkpoint1(fn, {x}, lin->parameters()) : fn({x});
    at::autocast::set_autocast_enabled(c10::DeviceType::CPU, false);
    at::autocast::clear_cache();
    EXPECT_EQ(y.scalar_type(), torch::kBFloat16);
    y.to(torch::kFloat).pow(2).sum().backward();
    GradMap g = grads_of(*lin);
    g["x"] = x.grad().clone();
    return g;
  };
  const auto plain = run(false), ckpt = run(true);
  expect_same_grads(plain, ckpt, 0.0, 0.0);
  EXPECT_FALSE(at::autocast::is_autocast_enabled(c10::DeviceType::CPU));  // state restored
}

// ---- the models ---------------------------------------------------------------------------

ActivationCheckpointing setting(bool encoder, bool sequence, int64_t chunk) {
  ActivationCheckpointing a;
  a.encoder = encoder;
  a.sequence = sequence;
  a.encoder_chunk = chunk;
  return a;
}

TEST(ActivationCheckpoint, ChunkedViTEqualsPlainViT) {
  torch::manual_seed(0);
  ViTOptions o = testing::tiny_vit_options();
  o.depth = 2;
  o.mask_token = true;
  ViT vit(o);
  const auto images0 = torch::randn({5, 3, 28, 28});
  const auto mask = torch::rand({5, 4}) > 0.5;
  auto run = [&](int64_t chunk) {
    vit->set_activation_checkpointing(chunk);
    vit->zero_grad();
    auto images = images0.clone().requires_grad_(true);
    auto loss = vit->forward(images, mask).pow(2).mean() + vit->forward(images).sin().mean();
    loss.backward();
    GradMap g = grads_of(*vit);
    g["images"] = images.grad().clone();
    return std::make_pair(loss.item<double>(), g);
  };
  const auto plain = run(0), one_chunk = run(8), chunks = run(2);  // 2: chunks of 2, 2, 1
  EXPECT_NEAR(one_chunk.first, plain.first, 1e-7);
  EXPECT_NEAR(chunks.first, plain.first, 1e-6);
  expect_same_grads(plain.second, one_chunk.second);
  expect_same_grads(plain.second, chunks.second);
}

struct TeacherInputs {
  torch::Tensor images, odometry, goals, target, valid, mask;
};

TeacherInputs teacher_inputs(const TeacherModel& teacher, const torch::Device& device) {
  torch::manual_seed(1);
  const auto f = torch::TensorOptions().device(device);
  TeacherInputs in;
  in.images = torch::randn({2, 5, 3, 28, 28}, f);
  in.odometry = torch::randn({2, 5, 7}, f);
  in.goals = torch::randn({2, 3, 3, 28, 28}, f);
  in.target = torch::randn({2, 3, 12}, f);
  in.valid = torch::ones({2, 3}, f.dtype(torch::kBool));
  in.mask = teacher->mim_mask(in.goals);
  return in;
}

// One teacher training step's loss (L_RPE + L_MIM) and gradients, as the teacher stage runs it.
std::pair<double, GradMap> teacher_step(TeacherModel& teacher, const TeacherInputs& in) {
  teacher->zero_grad();
  const auto obs = teacher->encode_frames(in.images, in.odometry);
  const auto memory = teacher->memory(obs);
  const auto rpe = rpe_loss(teacher->decode(memory, in.goals).to(torch::kFloat), in.target, in.valid);
  const auto mim = mim_loss(teacher->mim(memory, in.goals, in.mask).to(torch::kFloat), in.goals, in.mask, 14);
  const auto loss = rpe + mim;
  loss.backward();
  return {loss.item<double>(), grads_of(*teacher)};
}

TEST(ActivationCheckpoint, TeacherStepGradientsEqualWithoutCheckpointing) {
  torch::manual_seed(0);
  TeacherModel teacher(testing::tiny_teacher_options());
  const auto in = teacher_inputs(teacher, torch::kCPU);
  const auto plain = teacher_step(teacher, in);
  for (const auto& a : {setting(true, false, 3), setting(true, true, 3), setting(true, true, 64)}) {
    teacher->set_activation_checkpointing(a);
    const auto ckpt = teacher_step(teacher, in);
    EXPECT_NEAR(ckpt.first, plain.first, 1e-6 * std::abs(plain.first));
    expect_same_grads(plain.second, ckpt.second);
  }
}

struct RolloutInputs {
  torch::Tensor images, odometry;
  std::vector<int64_t> ends;
  std::vector<torch::Tensor> goals, targets, poses;
};

RolloutInputs rollout_inputs(const StudentModel& student, const torch::Device& device) {
  torch::manual_seed(2);
  const auto f = torch::TensorOptions().device(device);
  RolloutInputs in;
  in.images = torch::randn({2, 8, 3, 28, 28}, f);
  in.odometry = torch::randn({2, 8, 7}, f);
  in.ends = {3, 6, 8};
  for (size_t k = 0; k < in.ends.size(); ++k) {
    in.goals.push_back(torch::randn({2, 3, 3, 28, 28}, f));
    in.poses.push_back(torch::randn({2, 3, 12}, f));
    in.targets.push_back(torch::randn({2, student->options.memory.slots, student->options.memory.dim}, f));
  }
  return in;
}

// A distillation step as trainer::distill_step runs it: the memory detached every `bptt` steps,
// each piece's frames encoded in one ViT batch and the piece back-propagated when complete;
// loss = L_RPE + λ L_dist at every segment end.
std::pair<double, GradMap> distill_rollout(StudentModel& student, const RolloutInputs& in, int64_t bptt,
                                           double weight = 0.5) {
  student->zero_grad();
  auto memory = student->init_memory(in.images.size(0));
  double total = 0;
  size_t next_end = 0;
  torch::Tensor pending;
  for (int64_t start = 0; start < in.ends.back(); start += bptt) {
    const int64_t stop = std::min<int64_t>(start + bptt, in.ends.back());
    const auto obs =
        student->encode_frames(in.images.narrow(1, start, stop - start), in.odometry.narrow(1, start, stop - start));
    for (int64_t t = start; t < stop; ++t) {
      memory = student->update(memory, obs.select(1, t - start));
      if (next_end < in.ends.size() && t + 1 == in.ends[next_end]) {
        const auto pose = student->decode(memory, in.goals[next_end]).to(torch::kFloat);
        auto loss = rpe_loss(pose, in.poses[next_end]);
        if (weight > 0) {
          loss = loss +
                 weight * distillation_loss(student->distill_memory(memory).to(torch::kFloat), in.targets[next_end]);
        }
        pending = pending.defined() ? pending + loss : loss;
        ++next_end;
      }
    }
    if (pending.defined()) {
      total += pending.item<double>();
      pending.backward();
      pending = torch::Tensor();
    }
    memory = memory.detach();
  }
  return {total, grads_of(*student)};
}

TEST(ActivationCheckpoint, DistillationRolloutGradientsEqualWithoutCheckpointing) {
  torch::manual_seed(0);
  StudentModel student(testing::tiny_student_options());
  const auto in = rollout_inputs(student, torch::kCPU);
  for (int64_t bptt : {int64_t{8}, int64_t{5}}) {  // one piece; pieces of 5 + 3 (detach inside a segment)
    student->set_activation_checkpointing(setting(false, false, 0));
    const auto plain = distill_rollout(student, in, bptt);
    for (const auto& a : {setting(false, true, 0), setting(true, true, 4)}) {
      student->set_activation_checkpointing(a);
      const auto ckpt = distill_rollout(student, in, bptt);
      EXPECT_NEAR(ckpt.first, plain.first, 1e-6 * std::abs(plain.first)) << "bptt " << bptt;
      expect_same_grads(plain.second, ckpt.second);
    }
  }
}

TEST(ActivationCheckpoint, EveryStudentMemoryKindCheckpointsItsUpdate) {
  for (const std::string kind : {"gru", "lru", "xlstm", "moog", "ema"}) {
    torch::manual_seed(0);
    StudentModel student(testing::tiny_student_options(kind));
    const auto in = rollout_inputs(student, torch::kCPU);
    const auto plain = distill_rollout(student, in, 8, /*weight=*/0.0);
    student->set_activation_checkpointing(setting(true, true, 4));
    const auto ckpt = distill_rollout(student, in, 8, 0.0);
    EXPECT_NEAR(ckpt.first, plain.first, 1e-6 * std::abs(plain.first)) << kind;
    expect_same_grads(plain.second, ckpt.second);
  }
}

// ---- memory: bytes kept alive between forward and backward -------------------------------------

// Wraps the CPU allocator and counts live bytes (installed only inside one test). Its data
// pointers are "simple" (data == context), as raw_allocate callers require.
class CountingAllocator final : public c10::Allocator {
 public:
  static CountingAllocator& instance() {
    static CountingAllocator counting(c10::GetCPUAllocator());  // outlives every tensor it allocates
    return counting;
  }
  c10::DataPtr allocate(size_t n) override {
    void* p = base_->raw_allocate(n);
    {
      std::lock_guard<std::mutex> lock(mutex_);
      sizes_[p] = n;
    }
    live_ += static_cast<int64_t>(n);
    return {p, p, &CountingAllocator::release, c10::Device(c10::DeviceType::CPU)};
  }
  c10::DeleterFnPtr raw_deleter() const override { return &CountingAllocator::release; }
  void copy_data(void* dest, const void* src, std::size_t count) const override { default_copy_data(dest, src, count); }
  int64_t live() const { return live_.load(); }

 private:
  explicit CountingAllocator(c10::Allocator* base) : base_(base) {}
  static void release(void* p) {
    auto& self = instance();
    size_t n = 0;
    {
      std::lock_guard<std::mutex> lock(self.mutex_);
      auto it = self.sizes_.find(p);
      if (it != self.sizes_.end()) {
        n = it->second;
        self.sizes_.erase(it);
      }
    }
    self.live_ -= static_cast<int64_t>(n);
    self.base_->raw_deallocate(p);
  }
  c10::Allocator* base_;
  std::mutex mutex_;
  std::unordered_map<void*, size_t> sizes_;
  std::atomic<int64_t> live_{0};
};

// Live CPU bytes that a forward leaves for its backward (the graph's saved tensors + output).
int64_t bytes_kept_by_forward(const std::function<torch::Tensor()>& forward) {
  auto& counting = CountingAllocator::instance();
  c10::Allocator* previous = c10::GetCPUAllocator();
  c10::SetCPUAllocator(&counting, /*priority=*/255);
  const int64_t before = counting.live();
  torch::Tensor loss = forward();
  const int64_t kept = counting.live() - before;
  c10::SetCPUAllocator(previous, 255);
  loss.backward();  // the graph (and its bytes) go
  return kept;
}

TEST(ActivationCheckpoint, StoresLessBetweenForwardAndBackward) {
  torch::manual_seed(0);
  ObservationEncoderOptions o = testing::tiny_obs_options();
  o.vit.embed_dim = 64;
  o.vit.depth = 4;
  ObservationEncoder enc(o);
  const auto images = torch::randn({32, 3, 28, 28}), odom = torch::randn({32, 7});
  auto forward = [&] { return enc->forward(images, odom).pow(2).mean(); };
  enc->vit_->set_activation_checkpointing(0);
  const int64_t plain = bytes_kept_by_forward(forward);
  enc->vit_->set_activation_checkpointing(8);
  const int64_t ckpt = bytes_kept_by_forward(forward);
  ASSERT_GT(plain, 0);
  // 4 blocks keep ~20 activations of (N, 5, 64) each; checkpointed, the ViT keeps its output.
  EXPECT_LT(ckpt * 5, plain) << "plain " << plain << " B, checkpointed " << ckpt << " B";

  StudentModel student(testing::tiny_student_options());
  const auto obs = torch::randn({4, 16, student->options.memory.obs_dim});
  auto rollout = [&] {
    auto m = student->init_memory(4);
    for (int64_t t = 0; t < 16; ++t) m = student->update(m, obs.select(1, t));
    return m.pow(2).mean();
  };
  const int64_t plain_rollout = bytes_kept_by_forward(rollout);
  student->set_activation_checkpointing(setting(false, true, 0));
  const int64_t ckpt_rollout = bytes_kept_by_forward(rollout);
  std::cout << "[ bytes kept ] ViT plain " << plain << ", checkpointed " << ckpt << "; rollout plain " << plain_rollout
            << ", checkpointed " << ckpt_rollout << "\n";
  EXPECT_LT(ckpt_rollout * 5, plain_rollout)
      << "plain " << plain_rollout << " B, checkpointed " << ckpt_rollout << " B";
}

// ---- GPU, bf16 autocast (skipped without CUDA) -----------------------------------------------

// bf16 and GPU reductions: the recompute runs the same bf16 kernels, but the kernels picked
// under no-grad and under grad may differ (SDPA) and GPU backward sums in a nondeterministic
// order, so compare whole gradient tensors by relative norm.
void expect_close_grads_bf16(const GradMap& a, const GradMap& b) {
  ASSERT_EQ(a.size(), b.size());
  for (const auto& [name, g] : a) {
    ASSERT_TRUE(b.count(name)) << name;
    const auto x = g.to(torch::kFloat), y = b.at(name).to(torch::kFloat);
    const double rel = ((x - y).norm() / y.norm().clamp_min(1e-12)).item<double>();
    EXPECT_LT(rel, 2e-2) << name;
  }
}

TEST(ActivationCheckpoint, TeacherStepUnderBf16Autocast_CUDA) {
  SKIP_WITHOUT_CUDA();
  torch::manual_seed(0);
  TeacherModel teacher(testing::tiny_teacher_options());
  teacher->to(torch::kCUDA);
  const auto in = teacher_inputs(teacher, torch::kCUDA);
  auto step = [&] {
    Bf16 autocast;  // backward inside the region, as the stages do; the recompute runs on the engine's thread
    return teacher_step(teacher, in);
  };
  const auto plain = step();
  teacher->set_activation_checkpointing(setting(true, true, 4));
  const auto ckpt = step();
  EXPECT_NEAR(ckpt.first, plain.first, 1e-2 * std::abs(plain.first));
  expect_close_grads_bf16(plain.second, ckpt.second);
}

TEST(ActivationCheckpoint, DistillationRolloutUnderBf16Autocast_CUDA) {
  SKIP_WITHOUT_CUDA();
  torch::manual_seed(0);
  StudentModel student(testing::tiny_student_options());
  student->to(torch::kCUDA);
  const auto in = rollout_inputs(student, torch::kCUDA);
  auto step = [&] {
    Bf16 autocast;
    return distill_rollout(student, in, 5);
  };
  const auto plain = step();
  student->set_activation_checkpointing(setting(true, true, 4));
  const auto ckpt = step();
  EXPECT_NEAR(ckpt.first, plain.first, 1e-2 * std::abs(plain.first));
  expect_close_grads_bf16(plain.second, ckpt.second);
}

TEST(ActivationCheckpoint, RecomputeReplaysTheCudaRngState_CUDA) {
  SKIP_WITHOUT_CUDA();
  torch::manual_seed(3);
  auto x = (torch::rand({256}, torch::kCUDA) + 1.0).requires_grad_(true);
  auto y = checkpoint1(
      [](const std::vector<torch::Tensor>& in) { return in[0] * (torch::rand_like(in[0]) > 0.5).to(in[0].dtype()); },
      {x}, {});
  y.sum().backward();
  EXPECT_TRUE(x.grad().equal((y != 0).to(torch::kFloat)));
}

}  // namespace
}  // namespace chimera::models
