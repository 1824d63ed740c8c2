// Student memories of every kind (issue 14): shapes and memory sizes (paper defaults counted
// from the options, nothing allocated; tiny modules checked against the formula), O(1) updates,
// the LRU recurrence against a naive complex loop, xLSTM's stabilised gates against the
// unstabilised formula, EMA's update, the distillation view, and each kind overfitting a batch.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <chrono>
#include <cmath>
#include <complex>
#include <cstdlib>
#include <functional>
#include <iostream>
#include <set>
#include <string>
#include <vector>

#include "models/losses.h"
#include "models/memories/ema_memory.h"
#include "models/memories/lru_memory.h"
#include "models/memories/memory_factory.h"
#include "models/memories/moog_memory.h"
#include "models/memories/xlstm_memory.h"
#include "models/model_stats.h"
#include "models/student_model.h"
#include "tests/models/tiny_models.h"

namespace chimera::models {
namespace {

using testing::tiny_memory_options;

const std::vector<std::string> kKinds = {"kinaema", "moog", "lru", "ema", "xlstm", "gru"};

int64_t prod(const std::vector<int64_t>& v) {
  int64_t p = 1;
  for (int64_t x : v) p *= x;
  return p;
}

std::vector<int64_t> with_batch(int64_t b, const std::vector<int64_t>& state) {
  std::vector<int64_t> out = {b};
  out.insert(out.end(), state.begin(), state.end());
  return out;
}

TEST(StudentMemory, KindsAndUnknownKind) {
  EXPECT_EQ(student_memory_kinds(), kKinds);
  StudentMemoryOptions o;
  o.kind = "lstm";
  try {
    make_student_memory(o);
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("'lstm' is not one of kinaema|moog|lru|ema|xlstm|gru"), std::string::npos)
        << e.what();
  }
}

// Table 1's memory sizes at the default (paper) options, from the shapes alone.
TEST(StudentMemory, PaperMemorySizes) {
  auto shape = [](const std::string& kind) {
    StudentMemoryOptions o;  // defaults: paper sizes, decoder width 384
    o.kind = kind;
    return student_memory_shape(o);
  };
  EXPECT_EQ(shape("kinaema").values, 61440);  // 61.4k: 20 x 3072
  EXPECT_EQ(shape("gru").values, 3072);       // 3.1k
  EXPECT_EQ(shape("lru").values, 3072);       // 3.1k: 1536 complex
  EXPECT_EQ(shape("moog").values, 524288);    // 524.3k: 1024 x 512
  EXPECT_EQ(shape("ema").values, 153600);     // 153.6k: 20 x 7680
  // xLSTM: the matrix memory C is the paper's 2,359.3k; n and m add H d + H.
  const auto x = shape("xlstm");
  EXPECT_EQ(4 * 768 * 768, 2359296);
  EXPECT_EQ(x.values, 2359296 + 4 * 768 + 4);
  for (const auto& kind : kKinds) {
    const auto s = shape(kind);
    EXPECT_EQ(prod(s.state), s.values) << kind;
    EXPECT_EQ(s.token_dim % 384, 0) << kind;
  }
  // Decoder tokens: Kinaema 20 x 3072 -> 160 x 384, as in the paper.
  EXPECT_EQ(shape("kinaema").tokens * shape("kinaema").token_dim / 384, 160);
  EXPECT_EQ(shape("moog").token_dim, 384);  // 512 is not a multiple of 384: mapped
  EXPECT_EQ(shape("xlstm").tokens, 80);     // 4 heads x 20 queries of 768
  // Slot banks (distillation): kinaema, moog, ema; flat states have none.
  EXPECT_EQ(shape("kinaema").slots, 20);
  EXPECT_EQ(shape("ema").slots, 20);
  EXPECT_EQ(shape("moog").slots, 1024);
  EXPECT_EQ(shape("gru").slots, 0);
  EXPECT_EQ(shape("lru").slots, 0);
  EXPECT_EQ(shape("xlstm").slots, 0);
}

// Tiny modules: the allocated state, memory_values() and the formula agree; update keeps the
// shape; memory_tokens have the announced shape; the whole student decodes 12 numbers.
TEST(StudentMemory, TinyShapesPerKind) {
  for (const auto& kind : kKinds) {
    SCOPED_TRACE(kind);
    torch::manual_seed(0);
    const auto o = tiny_memory_options(kind);
    const auto shape = student_memory_shape(o);
    auto mem = make_student_memory(o);
    EXPECT_EQ(mem->shape().state, shape.state);
    auto m = mem->init_memory(3);
    ASSERT_EQ(m.sizes(), c10::IntArrayRef(with_batch(3, shape.state)));
    EXPECT_EQ(m.numel(), 3 * mem->memory_values());
    EXPECT_EQ(mem->memory_values(), shape.values);
    auto m1 = mem->update(m, torch::randn({3, o.obs_dim}));
    EXPECT_EQ(m1.sizes(), m.sizes());
    EXPECT_FALSE(torch::allclose(m1, m));
    auto tokens = mem->memory_tokens(m1);
    EXPECT_EQ(tokens.sizes(), (c10::IntArrayRef{3, shape.tokens, shape.token_dim}));
    EXPECT_EQ(shape.token_dim % o.token_dim, 0);
    EXPECT_THROW(mem->update(m, torch::randn({3, o.obs_dim + 1})), c10::Error);
    EXPECT_THROW(mem->update(torch::randn({3, shape.values + 1}), torch::randn({3, o.obs_dim})), c10::Error);
    if (shape.slots > 0) {
      EXPECT_EQ(mem->slot_view(m1).sizes(), (c10::IntArrayRef{3, shape.slots, shape.slot_dim}));
    } else {
      EXPECT_FALSE(mem->slot_view(m1).defined());
    }

    StudentModel s(testing::tiny_student_options(kind));
    EXPECT_EQ(s->memory_values(), shape.values);
    auto sm = s->init_memory(2);
    auto obs = s->encode_frames(torch::randn({2, 3, 3, 28, 28}), torch::randn({2, 3, 7}) * 0.1);
    for (int t = 0; t < 3; ++t) sm = s->update(sm, obs.select(1, t));
    EXPECT_EQ(s->decode(sm, torch::randn({2, 2, 3, 28, 28})).sizes(), (c10::IntArrayRef{2, 2, 12}));
  }
}

// Kinaema's parameter names (and so its checkpoints) are unchanged by the interface.
TEST(StudentMemory, KinaemaParameterNamesUnchanged) {
  StudentModel s(testing::tiny_student_options());
  std::set<std::string> names;
  for (const auto& p : s->named_parameters()) names.insert(p.key());
  for (const char* name :
       {"memory.memory0", "memory.slot_embed", "memory.correction.weight", "memory.gate.cells.0.weight_ih"}) {
    EXPECT_TRUE(names.count(name)) << name;
  }
  for (const auto& n : names) EXPECT_EQ(n.find("distill_map"), std::string::npos) << n;
}

int64_t graph_nodes(const torch::Tensor& out) {
  std::set<const torch::autograd::Node*> seen;
  std::vector<torch::autograd::Node*> stack = {out.grad_fn().get()};
  while (!stack.empty()) {
    auto* n = stack.back();
    stack.pop_back();
    if (!n || !seen.insert(n).second) continue;
    for (const auto& e : n->next_edges()) stack.push_back(e.function.get());
  }
  return static_cast<int64_t>(seen.size());
}

// O(1) in t: the state keeps its shape for 50 steps; the module keeps no hidden history
// (parameters and buffers untouched, the update a pure function of (M_{t-1}, õ_t)); one
// update's autograd graph has the same size at t = 1 and t = 50; the FLOP model has no t.
TEST(StudentMemory, UpdateIsConstantInTime) {
  for (const auto& kind : kKinds) {
    SCOPED_TRACE(kind);
    torch::manual_seed(1);
    const auto o = tiny_memory_options(kind);
    auto mem = make_student_memory(o);
    std::vector<torch::Tensor> before;
    for (const auto& p : mem->parameters()) before.push_back(p.detach().clone());
    for (const auto& b : mem->buffers()) before.push_back(b.detach().clone());
    const auto obs = torch::randn({50, 2, o.obs_dim});
    torch::Tensor m = mem->init_memory(2), m_at_40, m_at_41;
    int64_t nodes_first = 0, nodes_last = 0;
    for (int t = 0; t < 50; ++t) {
      auto next = mem->update(m.detach(), obs[t]);
      ASSERT_EQ(next.sizes(), m.sizes()) << "t = " << t;
      if (t == 0) nodes_first = graph_nodes(next);
      if (t == 49) nodes_last = graph_nodes(next);
      if (t == 40) m_at_40 = m.detach().clone(), m_at_41 = next.detach().clone();
      m = next;
    }
    EXPECT_EQ(nodes_first, nodes_last);
    EXPECT_TRUE(torch::isfinite(m).all().item<bool>());
    // Replaying step 41 after 50 steps gives the same result: nothing but M carries history.
    EXPECT_TRUE(torch::equal(mem->update(m_at_40, obs[40]).detach(), m_at_41));
    size_t i = 0;
    for (const auto& p : mem->parameters()) EXPECT_TRUE(torch::equal(p, before[i++]));
    for (const auto& b : mem->buffers()) EXPECT_TRUE(torch::equal(b, before[i++]));
    EXPECT_GT(student_memory_update_flops(o), 0.0);
  }
}

// The rollout split (prepare_observations once, update_prepared per step) is the same update,
// values and gradients; Kinaema's prepared input is the correction's õ half (width E).
TEST(StudentMemory, PreparedUpdateEqualsUpdate) {
  for (const auto& kind : kKinds) {
    SCOPED_TRACE(kind);
    torch::manual_seed(2);
    const auto o = tiny_memory_options(kind);
    auto mem = make_student_memory(o);
    const auto obs = torch::randn({2, 5, o.obs_dim});  // (B, T, obs_dim)
    const auto prepared = mem->prepare_observations(obs);
    if (kind == "kinaema") {
      EXPECT_EQ(prepared.size(-1), o.dim);
    }
    auto run = [&](bool split) {
      mem->zero_grad();
      torch::Tensor m = mem->init_memory(2);
      const auto x = split ? mem->prepare_observations(obs) : obs;
      for (int64_t t = 0; t < 5; ++t) {
        m = split ? mem->update_prepared(m, x.select(1, t)) : mem->update(m, x.select(1, t));
      }
      m.pow(2).sum().backward();
      std::vector<torch::Tensor> out = {m.detach()};
      for (const auto& p : mem->parameters()) out.push_back(p.grad().defined() ? p.grad().clone() : torch::zeros_like(p));
      return out;
    };
    const auto plain = run(false), split = run(true);
    ASSERT_EQ(plain.size(), split.size());
    for (size_t i = 0; i < plain.size(); ++i) {
      EXPECT_TRUE(torch::allclose(plain[i], split[i], 1e-5, 1e-6)) << (i ? "gradient " : "memory ") << i;
    }
  }
}

// ---- LRU -----------------------------------------------------------------------------------

TEST(LruMemory, StableRingInit) {
  torch::manual_seed(2);
  auto o = tiny_memory_options("lru");
  o.lru.state = 400;
  o.lru.r_min = 0.5;
  o.lru.r_max = 0.95;
  o.lru.max_phase = 1.0;
  LruMemory lru(o);
  const auto r = lru->lambda_modulus();
  EXPECT_LT(r.max().item<double>(), 1.0);
  EXPECT_GE(r.min().item<double>(), 0.5 - 1e-6);
  EXPECT_LE(r.max().item<double>(), 0.95 + 1e-6);
  const auto phase = torch::exp(lru->theta_log_);
  EXPECT_GE(phase.min().item<double>(), 0.0);
  EXPECT_LE(phase.max().item<double>(), 1.0 + 1e-6);
  // gamma normalisation sqrt(1 - |λ|^2) at init.
  EXPECT_TRUE(torch::allclose(torch::exp(lru->gamma_log_), torch::sqrt(1 - r * r), 1e-4, 1e-5));
  // |λ|^2 uniform on [r_min^2, r_max^2]: its mean is the midpoint (400 draws, loose bound).
  EXPECT_NEAR((r * r).mean().item<double>(), 0.5 * (0.25 + 0.9025), 0.05);
  // Paper defaults: ring [0.9, 0.999], still < 1.
  LruMemory paper_ring(tiny_memory_options("lru"));
  EXPECT_LT(paper_ring->lambda_modulus().max().item<double>(), 1.0);
  EXPECT_GE(paper_ring->lambda_modulus().min().item<double>(), 0.9 - 1e-6);
}

TEST(LruMemory, MatchesNaiveComplexLoop) {
  torch::manual_seed(3);
  const auto o = tiny_memory_options("lru");
  LruMemory lru(o);
  lru->to(torch::kDouble);
  const int64_t n = o.lru.state, in = o.obs_dim, out = o.lru.readout, steps = 12;
  const auto obs = torch::randn({steps, 1, in}, torch::kDouble);
  auto nu = lru->nu_log_.contiguous(), theta = lru->theta_log_.contiguous(), gl = lru->gamma_log_.contiguous();
  auto bw = lru->b_.contiguous(), cw = lru->c_.contiguous();
  auto b_acc = bw.accessor<double, 2>(), c_acc = cw.accessor<double, 2>();
  std::vector<std::complex<double>> x(n, 0.0);
  torch::Tensor m = lru->init_memory(1);
  for (int64_t t = 0; t < steps; ++t) {
    m = lru->update(m, obs[t]);
    auto u = obs[t][0].contiguous();
    auto u_acc = u.accessor<double, 1>();
    for (int64_t j = 0; j < n; ++j) {
      const std::complex<double> lambda =
          std::exp(std::complex<double>(-std::exp(nu[j].item<double>()), std::exp(theta[j].item<double>())));
      std::complex<double> bu = 0.0;
      for (int64_t k = 0; k < in; ++k) bu += std::complex<double>(b_acc[j][k], b_acc[n + j][k]) * u_acc[k];
      x[j] = lambda * x[j] + std::exp(gl[j].item<double>()) * bu;
    }
    for (int64_t j = 0; j < n; ++j) {
      ASSERT_NEAR(m[0][j].item<double>(), x[j].real(), 1e-10);
      ASSERT_NEAR(m[0][n + j].item<double>(), x[j].imag(), 1e-10);
    }
  }
  // Readout y = Re(C x), C stored as [Re C, -Im C].
  const auto y = lru->memory_tokens(m).view({out});
  for (int64_t r = 0; r < out; ++r) {
    std::complex<double> cx = 0.0;
    for (int64_t j = 0; j < n; ++j) cx += std::complex<double>(c_acc[r][j], -c_acc[r][n + j]) * x[j];
    EXPECT_NEAR(y[r].item<double>(), cx.real(), 1e-10);
  }
}

// ---- xLSTM ---------------------------------------------------------------------------------

// Unstabilised mLSTM in double with raw exponential gates: C, n and the read h.
struct NaiveMlstm {
  torch::Tensor c, n;  // (B, H, d, d), (B, H, d)
  void step(const XlstmInputs& in, bool exp_forget) {
    const auto i = torch::exp(in.i_pre);
    const auto f = exp_forget ? torch::exp(in.f_pre) : torch::sigmoid(in.f_pre);
    c = f.unsqueeze(-1).unsqueeze(-1) * c + i.unsqueeze(-1).unsqueeze(-1) * (in.v.unsqueeze(-1) * in.k.unsqueeze(-2));
    n = f.unsqueeze(-1) * n + i.unsqueeze(-1) * in.k;
  }
  torch::Tensor read(const torch::Tensor& q) const {  // q (H, R, d) -> (B, H, R, d)
    const auto num = torch::matmul(c, q.transpose(1, 2)).transpose(2, 3);
    const auto den = torch::matmul(q, n.unsqueeze(-1)).squeeze(-1).abs().clamp_min(1.0);
    return num / den.unsqueeze(-1);
  }
};

TEST(XlstmMemory, StabilisedGatesMatchUnstabilisedFormula) {
  for (bool exp_forget : {false, true}) {
    SCOPED_TRACE(exp_forget ? "exp forget" : "sigmoid forget");
    torch::manual_seed(4);
    auto o = tiny_memory_options("xlstm");
    o.xlstm.forget_gate = exp_forget ? "exp" : "sigmoid";
    XlstmMemory x(o);
    x->to(torch::kDouble);
    {
      // Input-dependent gates of both signs (the default init makes them input-independent).
      torch::NoGradGuard no_grad;
      x->igate_->weight.normal_(0.0, 0.5);
      x->fgate_->weight.normal_(0.0, 0.5);
      if (exp_forget) x->fgate_->bias.fill_(-0.3);
    }
    const int64_t b = 2, h = o.xlstm.heads, d = o.xlstm.head_dim;
    NaiveMlstm naive{torch::zeros({b, h, d, d}, torch::kDouble), torch::zeros({b, h, d}, torch::kDouble)};
    auto m = x->init_memory(b);
    for (int t = 0; t < 10; ++t) {
      const auto obs = torch::randn({b, o.obs_dim}, torch::kDouble);
      m = x->update(m, obs);
      naive.step(x->inputs(obs), exp_forget);
      const auto s = x->unpack(m);
      const auto scale = torch::exp(s.m);  // stabilised states = unstabilised x exp(-m)
      ASSERT_TRUE(torch::allclose(s.c * scale.unsqueeze(-1).unsqueeze(-1), naive.c, 1e-9, 1e-10)) << "t = " << t;
      ASSERT_TRUE(torch::allclose(s.n * scale.unsqueeze(-1), naive.n, 1e-9, 1e-10)) << "t = " << t;
      ASSERT_TRUE(torch::allclose(x->read(m), naive.read(x->queries_), 1e-9, 1e-10)) << "t = " << t;
    }
  }
}

TEST(XlstmMemory, LargeGatesStayFinite) {
  // i~ = 200: exp overflows float32 (and the unstabilised C), the stabilised state does not.
  torch::manual_seed(5);
  XlstmMemory x(tiny_memory_options("xlstm"));
  {
    torch::NoGradGuard no_grad;
    x->igate_->bias.fill_(200.0);
  }
  EXPECT_TRUE(std::isinf(std::exp(200.0f)));
  auto m = x->init_memory(2);
  for (int t = 0; t < 20; ++t) m = x->update(m, torch::randn({2, x->options.obs_dim}));
  EXPECT_TRUE(torch::isfinite(m).all().item<bool>());
  EXPECT_TRUE(torch::isfinite(x->memory_tokens(m)).all().item<bool>());
}

// ---- EMA, MooG -----------------------------------------------------------------------------

TEST(EmaMemory, UpdateIsTheMovingAverage) {
  torch::manual_seed(6);
  const auto o = tiny_memory_options("ema");
  EmaMemory ema(o);
  const auto a = ema->decay();
  EXPECT_GT(a.min().item<double>(), 0.0);
  EXPECT_LT(a.max().item<double>(), 1.0);
  EXPECT_NEAR((1.0 / (1.0 - a)).min().item<double>(), 2.0, 1e-3);  // time constants 2 .. 1000
  EXPECT_NEAR((1.0 / (1.0 - a)).max().item<double>(), 1000.0, 1.0);
  auto m = torch::randn({2, o.ema.slots, o.ema.dim}), obs = torch::randn({2, o.obs_dim});
  auto expected = a.view({1, -1, 1}) * m + (1 - a.view({1, -1, 1})) * ema->proj_(obs).view({2, o.ema.slots, o.ema.dim});
  EXPECT_TRUE(torch::allclose(ema->update(m, obs), expected));
}

TEST(MoogMemory, ObservationTokensAndTokenMap) {
  torch::manual_seed(7);
  const auto o = tiny_memory_options("moog");
  MoogMemory moog(o);
  auto obs = torch::randn({2, o.obs_dim});
  EXPECT_EQ(moog->observation_tokens(obs).sizes(), (c10::IntArrayRef{2, o.obs_patches + 1, o.moog.dim}));
  ASSERT_TRUE(moog->to_tokens_);  // 24 is not a multiple of 16
  EXPECT_EQ(moog->memory_tokens(moog->init_memory(2)).sizes(), (c10::IntArrayRef{2, o.moog.tokens, 16}));
  auto bad = o;
  bad.obs_odom_dim = 5;
  EXPECT_THROW(MoogMemory{bad}, c10::Error);
}

// ---- distillation view ---------------------------------------------------------------------

TEST(StudentModel, DistillMemoryBySlots) {
  torch::manual_seed(8);
  auto o = testing::tiny_student_options("ema");  // 4 slots of 32
  o.distill_dim = 20;                             // a teacher of width 20: mapped per slot
  StudentModel s(o);
  ASSERT_TRUE(s->distill_map_);
  EXPECT_TRUE(s->distillable(4));
  EXPECT_FALSE(s->distillable(5));
  EXPECT_EQ(s->distill_memory(s->init_memory(3)).sizes(), (c10::IntArrayRef{3, 4, 20}));
  // Kinaema at the teacher's width: the memory itself, no map.
  auto k = testing::tiny_student_options();
  k.distill_dim = k.memory.dim;
  StudentModel ks(k);
  EXPECT_FALSE(ks->distill_map_);
  auto km = ks->init_memory(2);
  EXPECT_TRUE(torch::equal(ks->distill_memory(km), km));
  // ... unless the map is asked for: then slot by slot through one Linear.
  k.distill_map_always = true;
  StudentModel km_map(k);
  ASSERT_TRUE(km_map->distill_map_);
  const auto slots = torch::rand({2, k.memory.slots, k.memory.dim}) * 2 - 1;
  const auto mapped = km_map->distill_memory(slots);
  EXPECT_EQ(mapped.sizes(), slots.sizes());
  const int64_t last = k.memory.slots - 1;
  EXPECT_TRUE(torch::allclose(mapped[1][last], km_map->distill_map_(slots[1][last].unsqueeze(0))[0], 1e-6, 1e-6));
  EXPECT_FALSE(torch::allclose(mapped, slots));
  // Flat states have no slots.
  for (const char* kind : {"gru", "lru", "xlstm"}) {
    StudentModel f(testing::tiny_student_options(kind));
    EXPECT_FALSE(f->distillable(4)) << kind;
    EXPECT_THROW(f->distill_memory(f->init_memory(1)), c10::Error) << kind;
  }
}

// ---- training ------------------------------------------------------------------------------

// Every other kind's tiny student overfits one fixed batch (L_RPE / 10 within 300 steps),
// as Kinaema's does in TrainingSanity.TinyStudentOverfitsOneBatch.
TEST(StudentMemory, EveryKindOverfitsOneBatch) {
  constexpr int kSteps = 300;
  constexpr double kLr = 3e-3;
  torch::manual_seed(123);
  const auto images = torch::randn({2, 6, 3, 28, 28}), odometry = torch::randn({2, 6, 7}) * 0.1;
  const auto goals = torch::randn({2, 2, 3, 28, 28}), target = torch::randn({2, 2, 12});
  for (const auto& kind : kKinds) {
    if (kind == "kinaema") continue;  // TrainingSanity.TinyStudentOverfitsOneBatch
    SCOPED_TRACE(kind);
    const auto start = std::chrono::steady_clock::now();
    torch::manual_seed(0);
    StudentModel s(testing::tiny_student_options(kind));
    torch::optim::AdamW opt(s->parameters(), torch::optim::AdamWOptions(kLr).weight_decay(0.0));
    double first = 0, last = 0;
    for (int step = 0; step < kSteps; ++step) {
      for (auto& group : opt.param_groups()) {
        static_cast<torch::optim::AdamWOptions&>(group.options()).lr(kLr * (1.0 - static_cast<double>(step) / kSteps));
      }
      auto obs = s->encode_frames(images, odometry);
      auto m = s->init_memory(2);
      for (int t = 0; t < 6; ++t) m = s->update(m, obs.select(1, t));
      auto loss = rpe_loss(s->decode(m, goals), target);
      opt.zero_grad();
      loss.backward();
      opt.step();
      if (step == 0) first = loss.item<double>();
      last = loss.item<double>();
    }
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (std::getenv("CHIMERA_TEST_VERBOSE")) {
      std::cerr << kind << ": loss " << first << " -> " << last << " in " << seconds << " s\n";
    }
    EXPECT_LT(last, first / 10.0) << "first " << first << " last " << last;
  }
}

}  // namespace
}  // namespace chimera::models
