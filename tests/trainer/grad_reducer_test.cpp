// The overlapped gradient reducer (trainer/grad_reducer.h). Runs at world size
// 1 (plain ctest) and under `mpirun -np 2` and `-np 3` (uneven shards), where
// every rank compares what the distributed run gives with the single-process
// computation of the same global batch, done locally.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <set>
#include <thread>

#include "launch/world.h"
#include "tests/trainer/reference_grad_sync.h"
#include "trainer/grad_buckets.h"
#include "trainer/grad_reducer.h"

namespace chimera::trainer {
namespace {

launch::CommunicatorPtr comm() {
  static launch::CommunicatorPtr c = [] {
    launch::CommunicatorOptions options;
    options.timeout_s = 60;
    return launch::World::init({/*use_cuda=*/false}).new_communicator(options, torch::Device(torch::kCPU));
  }();
  return c;
}

bool contains(const std::string& text, const std::string& part) { return text.find(part) != std::string::npos; }

// Small MLP: 6 -> hidden -> 16 -> 3, seeded.
torch::nn::Sequential make_model(uint64_t seed, int64_t hidden = 16) {
  torch::manual_seed(seed);
  return torch::nn::Sequential(torch::nn::Linear(6, hidden), torch::nn::Tanh(), torch::nn::Linear(hidden, 16),
                               torch::nn::Tanh(), torch::nn::Linear(16, 3));
}

// Tiny buckets so a small model spans several (each about one layer).
GradReducerOptions small_buckets() {
  GradReducerOptions o;
  o.first_bucket_mb = 64.0 / (1024 * 1024);  // 64 bytes: the last bias alone
  o.bucket_mb = 400.0 / (1024 * 1024);
  return o;
}

struct Batch {
  torch::Tensor x;  // (N, 6)
  torch::Tensor y;  // (N, 3)
};

// The same global batch on every rank; `step` varies it.
Batch global_batch(int64_t n, int step) {
  auto gen = torch::make_generator<at::CPUGeneratorImpl>(1234 + step);
  return {torch::randn({n, 6}, gen), torch::randn({n, 3}, gen)};
}

// Rank r's contiguous shard of n rows over `world` ranks (sizes differ by at most one).
std::pair<int64_t, int64_t> shard(int64_t n, int rank, int world) {
  const int64_t base = n / world, extra = n % world;
  const int64_t begin = rank * base + std::min<int64_t>(rank, extra);
  return {begin, base + (rank < extra ? 1 : 0)};
}

torch::Tensor loss_of(torch::nn::Sequential& model, const torch::Tensor& x, const torch::Tensor& y) {
  return torch::mse_loss(model->forward(x), y);
}

double max_abs_diff(const std::vector<torch::Tensor>& a, const std::vector<torch::Tensor>& b) {
  EXPECT_EQ(a.size(), b.size());
  double m = 0;
  for (size_t i = 0; i < a.size(); ++i) m = std::max(m, (a[i] - b[i]).abs().max().item<double>());
  return m;
}

std::vector<torch::Tensor> grads(torch::nn::Module& m) {
  std::vector<torch::Tensor> out;
  for (auto& p : m.parameters()) out.push_back(p.grad().defined() ? p.grad().clone() : torch::zeros_like(p));
  return out;
}

std::vector<torch::Tensor> values(torch::nn::Module& m) {
  std::vector<torch::Tensor> out;
  for (auto& p : m.parameters()) out.push_back(p.detach().clone());
  return out;
}

TEST(GradBuckets, ReverseOrderSmallFirstBucketEveryParameterOnce) {
  std::vector<torch::Tensor> params{torch::zeros({100}), torch::zeros({10}), torch::zeros({50}), torch::zeros({5}),
                                    torch::zeros({1000})};
  // 4-byte floats: first bucket 40 bytes, others 400 bytes.
  auto buckets = assign_grad_buckets(params, 40, 400);
  ASSERT_EQ(buckets.size(), 2u);
  EXPECT_EQ(buckets[0].params, (std::vector<size_t>{4}));  // the last parameter, alone (over the cap)
  EXPECT_EQ(buckets[1].params, (std::vector<size_t>{3, 2, 1, 0}));  // 5+50+10+100 = 165 floats >= 100
  EXPECT_EQ(buckets[1].offsets, (std::vector<int64_t>{0, 5, 55, 65}));
  EXPECT_EQ(buckets[1].numel, 165);
}

TEST(GradReducer, EveryRankStartsFromRankZeroWeights) {
  auto c = comm();
  auto model = make_model(100 + c->rank());  // different on every rank
  GradReducer reducer(*model, c, small_buckets());
  reducer.broadcast_parameters();
  auto reference = make_model(100);  // rank 0's
  EXPECT_EQ(max_abs_diff(values(*model), values(*reference)), 0.0);
}

TEST(GradReducer, ShapeMismatchNamesTheParameterAndRank) {
  auto c = comm();
  if (c->size() == 1) GTEST_SKIP() << "needs two ranks";
  auto model = make_model(7, c->rank() == 1 ? 17 : 16);
  GradReducer reducer(*model, c, small_buckets());
  try {
    reducer.broadcast_parameters();
    FAIL() << "mismatch accepted";
  } catch (const std::runtime_error& e) {
    const std::string what = e.what();
    EXPECT_TRUE(contains(what, "parameter '0.weight'")) << what;
    EXPECT_TRUE(contains(what, "[17, 6] on rank 1")) << what;
    EXPECT_TRUE(contains(what, "[16, 6] on rank 0")) << what;
  }
}

// The same global batch trained for a few steps on this world and on one
// process (computed locally) gives the same parameters. Shards are uneven at 3 ranks.
void check_equivalence(bool adam) {
  auto c = comm();
  const int64_t n = 8;
  auto model = make_model(100 + c->rank());
  GradReducer reducer(*model, c, small_buckets());
  reducer.broadcast_parameters();
  auto reference = make_model(100);
  std::unique_ptr<torch::optim::Optimizer> opt, ref_opt;
  if (adam) {
    opt = std::make_unique<torch::optim::Adam>(model->parameters(), torch::optim::AdamOptions(1e-2));
    ref_opt = std::make_unique<torch::optim::Adam>(reference->parameters(), torch::optim::AdamOptions(1e-2));
  } else {
    opt = std::make_unique<torch::optim::SGD>(model->parameters(), torch::optim::SGDOptions(0.1).momentum(0.9));
    ref_opt = std::make_unique<torch::optim::SGD>(reference->parameters(), torch::optim::SGDOptions(0.1).momentum(0.9));
  }
  const auto [begin, count] = shard(n, c->rank(), c->size());
  reducer.set_grad_scale(static_cast<double>(count) / n);  // mean over the local rows -> global mean
  for (int step = 0; step < 4; ++step) {
    auto batch = global_batch(n, step);
    opt->zero_grad();
    loss_of(model, batch.x.narrow(0, begin, count), batch.y.narrow(0, begin, count)).backward();
    reducer.finalize();
    ref_opt->zero_grad();
    loss_of(reference, batch.x, batch.y).backward();
    EXPECT_LE(max_abs_diff(grads(*model), grads(*reference)), 1e-5) << "step " << step;
    opt->step();
    ref_opt->step();
  }
  const double diff = max_abs_diff(values(*model), values(*reference));
  EXPECT_LE(diff, 1e-5) << "world " << c->size();
  // And every rank holds the same parameters (bitwise: same reduced gradients).
  for (auto& v : values(*model)) {
    auto gathered = c->all_gather(v);
    for (int r = 1; r < c->size(); ++r) EXPECT_TRUE(gathered[r].equal(gathered[0]));
  }
}

TEST(GradReducer, SameParametersAsOneProcessSgd) { check_equivalence(/*adam=*/false); }
TEST(GradReducer, SameParametersAsOneProcessAdam) { check_equivalence(/*adam=*/true); }

TEST(GradReducer, DefaultScaleAveragesEqualShards) {
  auto c = comm();
  const int64_t n = 4 * c->size();
  auto model = make_model(5);
  auto reference = make_model(5);
  GradReducer reducer(*model, c);  // default buckets: one bucket for this model
  EXPECT_DOUBLE_EQ(reducer.grad_scale(), 1.0 / c->size());
  auto batch = global_batch(n, 0);
  const auto [begin, count] = shard(n, c->rank(), c->size());
  loss_of(model, batch.x.narrow(0, begin, count), batch.y.narrow(0, begin, count)).backward();
  reducer.finalize();
  loss_of(reference, batch.x, batch.y).backward();
  EXPECT_LE(max_abs_diff(grads(*model), grads(*reference)), 1e-6);
}

TEST(GradReducer, OverlappedEqualsReduceAfterBackward) {
  auto c = comm();
  auto overlapped = make_model(11);
  auto plain = make_model(11);
  GradReducer reducer(*overlapped, c, small_buckets());
  for (int step = 0; step < 2; ++step) {
    auto batch = global_batch(6, 10 + step);
    // Different data per rank: the reduction has something to do.
    auto x = batch.x * (c->rank() + 1), y = batch.y;
    overlapped->zero_grad();
    loss_of(overlapped, x, y).backward();
    reducer.finalize();
    plain->zero_grad();
    loss_of(plain, x, y).backward();
    all_reduce_gradients(plain->parameters(), *c, 1.0 / c->size());
    EXPECT_LE(max_abs_diff(grads(*overlapped), grads(*plain)), 1e-6) << "step " << step;
  }
}

TEST(GradReducer, NoSyncAccumulationEqualsOneDoubleBatch) {
  auto c = comm();
  auto accumulated = make_model(21);
  auto whole = make_model(21);
  GradReducer acc_reducer(*accumulated, c, small_buckets());
  GradReducer whole_reducer(*whole, c, small_buckets());
  auto batch = global_batch(8, 3 + c->rank());  // 8 local rows: 2 micro-batches of 4
  {
    auto guard = acc_reducer.no_sync();
    EXPECT_TRUE(acc_reducer.no_sync_enabled());
    (loss_of(accumulated, batch.x.narrow(0, 0, 4), batch.y.narrow(0, 0, 4)) * 0.5).backward();
    EXPECT_EQ(acc_reducer.buckets_launched(), 0);  // nothing communicated while accumulating
  }
  EXPECT_FALSE(acc_reducer.no_sync_enabled());
  (loss_of(accumulated, batch.x.narrow(0, 4, 4), batch.y.narrow(0, 4, 4)) * 0.5).backward();
  acc_reducer.finalize();
  loss_of(whole, batch.x, batch.y).backward();
  whole_reducer.finalize();
  EXPECT_LE(max_abs_diff(grads(*accumulated), grads(*whole)), 1e-6);
}

TEST(GradReducer, BucketAllReduceStartsBeforeBackwardFinishes) {
  auto c = comm();
  // Deep enough that the first layer's gradient comes well after the last's.
  torch::manual_seed(3);
  torch::nn::Sequential model;
  for (int k = 0; k < 6; ++k) {
    model->push_back(torch::nn::Linear(64, 64));
    model->push_back(torch::nn::Tanh());
  }
  GradReducerOptions o;
  o.first_bucket_mb = 1e-6;  // every parameter its own bucket
  o.bucket_mb = 1e-6;
  GradReducer reducer(*model, c, o);
  ASSERT_EQ(reducer.buckets().size(), 12u);
  // Fires when backward reaches the first layer's weight: the last bucket to fill.
  std::atomic<int64_t> launched_then{-1};
  std::atomic<bool> first_started_then{false};
  auto first_weight = model->parameters().front();
  first_weight.register_hook([&](torch::Tensor grad) {
    launched_then = reducer.buckets_launched();
    // The communication thread picks bucket 0 up while we are still in backward.
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(5);
    while (!reducer.bucket_started(0) && std::chrono::steady_clock::now() < deadline)
      std::this_thread::sleep_for(std::chrono::microseconds(100));
    first_started_then = reducer.bucket_started(0);
    return grad;
  });
  auto x = torch::randn({32, 64});
  model->forward(x).pow(2).mean().backward();
  EXPECT_GE(launched_then.load(), 1);
  EXPECT_LT(launched_then.load(), 12);  // backward was not finished
  EXPECT_TRUE(first_started_then.load());
  reducer.finalize();
  auto stats = reducer.stats();
  EXPECT_EQ(stats.step, 0);
  EXPECT_EQ(stats.buckets, 12);
  EXPECT_EQ(stats.buckets_launched_in_backward, 12);
  EXPECT_EQ(stats.unused_parameters, 0);
  EXPECT_GE(stats.exposed_ms, 0.0);
}

// A parameter only some ranks use (or none) gets reduced all the same: no deadlock.
TEST(GradReducer, UnusedParametersDoNotDeadlock) {
  auto c = comm();
  torch::manual_seed(4);
  torch::nn::Sequential model(torch::nn::Linear(4, 4), torch::nn::Linear(4, 4), torch::nn::Linear(4, 4));
  torch::manual_seed(4);
  torch::nn::Sequential plain(torch::nn::Linear(4, 4), torch::nn::Linear(4, 4), torch::nn::Linear(4, 4));
  GradReducer reducer(*model, c, small_buckets());
  auto run = [&](torch::nn::Sequential& m) {
    auto x = torch::ones({2, 4}) * (c->rank() + 1);
    auto h = m[0]->as<torch::nn::Linear>()->forward(x);
    if (c->rank() == 0) h = m[1]->as<torch::nn::Linear>()->forward(h);  // layer 1: rank 0 only; layer 2: nobody
    h.sum().backward();
  };
  run(model);
  reducer.finalize();
  run(plain);
  all_reduce_gradients(plain->parameters(), *c, 1.0 / c->size());
  EXPECT_LE(max_abs_diff(grads(*model), grads(*plain)), 1e-6);
  EXPECT_EQ(reducer.stats().unused_parameters, c->rank() == 0 ? 2 : 4);
  EXPECT_TRUE(model[2]->as<torch::nn::Linear>()->weight.grad().defined());
  EXPECT_EQ(model[2]->as<torch::nn::Linear>()->weight.grad().abs().sum().item<float>(), 0.0f);
  // The next step works as usual.
  model->zero_grad();
  run(model);
  reducer.finalize();
}

TEST(GradReducer, ClipsTheGlobalNormOfTheReducedGradients) {
  auto c = comm();
  auto model = make_model(31);
  auto reference = make_model(31);
  GradReducer reducer(*model, c, small_buckets());
  auto batch = global_batch(4, 0);
  (loss_of(model, batch.x, batch.y) * 100).backward();
  reducer.finalize();
  (loss_of(reference, batch.x, batch.y) * 100).backward();
  const double expected = torch::nn::utils::clip_grad_norm_(reference->parameters(), 0.5);
  const double norm = reducer.clip_grad_norm(0.5).item<double>();
  EXPECT_NEAR(norm, expected, 1e-4 * expected);
  EXPECT_GT(norm, 0.5);
  EXPECT_LE(max_abs_diff(grads(*model), grads(*reference)), 1e-6);
  EXPECT_NEAR(reducer.clip_grad_norm(0).item<double>(), 0.5, 1e-4);  // measure only
}

TEST(GradReducer, TwoBackwardsWithoutNoSyncIsAnError) {
  auto c = comm();
  if (c->size() > 1) GTEST_SKIP() << "the error would leave the other ranks' buckets unmatched";
  auto model = make_model(41);
  GradReducer reducer(*model, c, small_buckets());
  auto batch = global_batch(4, 0);
  loss_of(model, batch.x, batch.y).backward();
  EXPECT_ANY_THROW(loss_of(model, batch.x, batch.y).backward());
}

// finalize() makes each .grad() an alias of its reduced bucket (no copy back); the optimizer's
// zero_grad either drops it (set_to_none) or zeros it in place, as reducer.zero_grad() zeros
// the buckets, after which autograd accumulates straight into them. Each way gives the
// gradients (clipped) and the weights of a plain backward.
TEST(GradReducer, GradientsAreBucketViewsWhicheverWayTheyAreZeroed) {
  auto c = comm();
  enum Zero { kOptimizerSetToNone, kOptimizerZeros, kReducer };
  for (const Zero zero : {kOptimizerSetToNone, kOptimizerZeros, kReducer}) {
    auto model = make_model(51);
    GradReducer reducer(*model, c, small_buckets());
    reducer.broadcast_parameters();
    auto reference = make_model(51);
    torch::optim::SGD opt(model->parameters(), torch::optim::SGDOptions(0.1));
    torch::optim::SGD ref_opt(reference->parameters(), torch::optim::SGDOptions(0.1));
    for (int step = 0; step < 3; ++step) {
      auto batch = global_batch(4, step);  // the same rows on every rank: the average is the local gradient
      if (zero == kReducer) reducer.zero_grad();
      else opt.zero_grad(/*set_to_none=*/zero == kOptimizerSetToNone);
      loss_of(model, batch.x, batch.y).backward();
      reducer.finalize();
      reducer.clip_grad_norm(0.05);
      ref_opt.zero_grad();
      loss_of(reference, batch.x, batch.y).backward();
      torch::nn::utils::clip_grad_norm_(reference->parameters(), 0.05);
      EXPECT_LE(max_abs_diff(grads(*model), grads(*reference)), 1e-6) << "step " << step << " zeroing " << zero;
      // The gradients share one storage per bucket (each had its own before finalize).
      std::set<const void*> storages;
      for (const auto& p : model->parameters()) storages.insert(p.grad().storage().data());
      EXPECT_EQ(storages.size(), reducer.buckets().size());
      EXPECT_GT(reducer.buckets().size(), 1u);
      opt.step();
      ref_opt.step();
    }
    EXPECT_LE(max_abs_diff(values(*model), values(*reference)), 1e-6);
  }
}

}  // namespace
}  // namespace chimera::trainer
