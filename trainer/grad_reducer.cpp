#include "trainer/grad_reducer.h"

#include <c10/core/Event.h>
#include <c10/core/impl/VirtualGuardImpl.h>
#include <c10/util/strides.h>
#include <torch/csrc/autograd/function_hook.h>
#include <torch/csrc/autograd/variable.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <mutex>
#include <optional>
#include <sstream>

namespace chimera::trainer {
namespace {

constexpr int kMaxDims = 8;  // signature slots for a shape; deeper tensors are hashed

std::string shape_string(const int64_t* sig) {
  // sig: [dtype, ndim, d0..d7]
  std::ostringstream os;
  os << c10::toString(static_cast<torch::ScalarType>(sig[0])) << "[";
  for (int64_t d = 0; d < std::min<int64_t>(sig[1], kMaxDims); ++d) os << (d ? ", " : "") << sig[2 + d];
  if (sig[1] > kMaxDims) os << ", ...";
  os << "]";
  return os.str();
}

}  // namespace

GradReducerOptions GradReducerOptions::from_config(const config::DistributedConfig& config) {
  GradReducerOptions options;
  options.bucket_mb = config.bucket_mb;
  options.first_bucket_mb = config.first_bucket_mb;
  return options;
}

struct GradReducer::State {
  launch::CommunicatorPtr comm;
  std::vector<std::string> names;
  std::vector<torch::Tensor> params;
  NamedTensors buffers;
  std::vector<std::shared_ptr<torch::autograd::Node>> accumulators;  // keep the hooked nodes alive
  std::vector<GradBucket> layout;
  std::vector<torch::Tensor> flats;     // (bucket numel,) one per bucket
  std::vector<size_t> param_bucket;     // parameter -> bucket
  std::vector<int64_t> param_offset;    // parameter -> offset in its bucket

  mutable std::mutex mutex;
  bool no_sync = false;
  double scale = 1;
  // Per-step progress.
  std::vector<char> ready;
  std::vector<int64_t> pending;  // parameters still missing per bucket
  std::vector<launch::WorkPtr> works;
  size_t next_launch = 0;
  std::atomic<int64_t> launched{0};
  int64_t launched_in_backward = 0;
  int64_t step = 0;

  GradReducerStats stats;
  // CUDA: the compute stream's idle span of the last unresolved step.
  std::optional<c10::Event> exposed_begin, exposed_end;
  int64_t exposed_step = -1;

  // Parameter i's slice of its bucket, shaped like the parameter (made once, see make_aliases).
  std::vector<torch::Tensor> aliases;

  // Not autograd views (set_ on the bucket's storage): torch::optim::Optimizer::zero_grad()
  // detaches gradients in place, which autograd forbids for views.
  void make_aliases() {
    torch::NoGradGuard no_grad;
    for (size_t i = 0; i < params.size(); ++i) {
      const auto& flat = flats[param_bucket[i]];
      const auto& p = params[i];
      aliases.push_back(torch::empty({0}, flat.options())
                            .set_(flat.storage(), flat.storage_offset() + param_offset[i], p.sizes(),
                                  c10::contiguous_strides(p.sizes())));
    }
  }

  // Whether parameter i's .grad() is its bucket view already (bound by finalize() and kept by
  // zero_grad(set_to_none=false) or no_sync accumulation): autograd then accumulated into it.
  bool bound(size_t i) const {
    const auto& grad = params[i].grad();
    return grad.defined() && grad.data_ptr() == aliases[i].data_ptr() && grad.is_contiguous();
  }

  // Makes every .grad() its bucket alias (no copy: the buckets hold the values by then).
  void bind_all() {
    for (size_t i = 0; i < params.size(); ++i) {
      if (!bound(i)) params[i].mutable_grad() = aliases[i];
    }
  }

  // Brings parameter i's gradient into its bucket (unscaled: the bucket is scaled as a whole
  // at launch); launches buckets that are now complete.
  void mark_ready(size_t i, bool from_hook) {
    TORCH_CHECK(!ready[i], "GradReducer: parameter '", names[i],
                "' received a gradient twice in one step: run one synchronized backward per step and wrap the "
                "earlier ones in no_sync()");
    ready[i] = 1;
    const auto& grad = params[i].grad();
    if (!bound(i)) {
      if (grad.defined()) {
        TORCH_CHECK(grad.layout() == torch::kStrided, "GradReducer: sparse gradient for '", names[i], "'");
        aliases[i].copy_(grad);
      } else {
        aliases[i].zero_();
      }
    }
    if (--pending[param_bucket[i]] == 0) launch_ready(from_hook);
  }

  void launch_ready(bool from_hook) {
    while (next_launch < layout.size() && pending[next_launch] == 0) {
      if (scale != 1.0) flats[next_launch].mul_(scale);  // the average: one op per bucket, not per parameter
      works[next_launch] =
          comm->all_reduce_async(flats[next_launch], launch::ReduceOp::kSum, "grad bucket " + std::to_string(next_launch));
      ++next_launch;
      ++launched;
      if (from_hook) ++launched_in_backward;
    }
  }

  void reset_step() {
    std::fill(ready.begin(), ready.end(), 0);
    for (size_t b = 0; b < layout.size(); ++b) {
      pending[b] = static_cast<int64_t>(layout[b].params.size());
      works[b].reset();
    }
    next_launch = 0;
    launched = 0;
    launched_in_backward = 0;
  }

  void resolve_cuda_timing() {
    if (exposed_end && exposed_end->query()) {
      stats.exposed_ms = exposed_begin->elapsedTime(*exposed_end);
      stats.step = exposed_step;
      exposed_begin.reset();
      exposed_end.reset();
    }
  }
};

namespace {

// Runs after AccumulateGrad has written param.grad(): the DDP hook point.
class ReadyHook : public torch::autograd::FunctionPostHook {
 public:
  ReadyHook(std::weak_ptr<GradReducer::State> state, size_t index) : state_(std::move(state)), index_(index) {}
  torch::autograd::variable_list operator()(const torch::autograd::variable_list& outputs,
                                            const torch::autograd::variable_list&) override;

 private:
  std::weak_ptr<GradReducer::State> state_;
  size_t index_;
};

torch::autograd::variable_list ReadyHook::operator()(const torch::autograd::variable_list& outputs,
                                                     const torch::autograd::variable_list&) {
  auto state = state_.lock();  // expired: the reducer is gone, the hook does nothing
  if (!state) return outputs;
  torch::NoGradGuard no_grad;
  std::lock_guard<std::mutex> lock(state->mutex);
  if (!state->no_sync) state->mark_ready(index_, /*from_hook=*/true);
  return outputs;
}

NamedTensors trainable(const torch::nn::Module& module) {
  NamedTensors out;
  for (const auto& item : module.named_parameters(/*recurse=*/true)) {
    if (item.value().requires_grad()) out.emplace_back(item.key(), item.value());
  }
  return out;
}

NamedTensors buffers_of(const torch::nn::Module& module) {
  NamedTensors out;
  for (const auto& item : module.named_buffers(/*recurse=*/true)) out.emplace_back(item.key(), item.value());
  return out;
}

}  // namespace

GradReducer::GradReducer(torch::nn::Module& module, launch::CommunicatorPtr comm, GradReducerOptions options)
    : GradReducer(trainable(module), buffers_of(module), std::move(comm), options) {}

GradReducer::GradReducer(NamedTensors parameters, NamedTensors buffers, launch::CommunicatorPtr comm,
                         GradReducerOptions options)
    : state_(std::make_shared<State>()) {
  TORCH_CHECK(comm, "GradReducer: no communicator");
  TORCH_CHECK(options.bucket_mb > 0 && options.first_bucket_mb > 0, "GradReducer: bucket sizes must be > 0");
  auto& s = *state_;
  s.comm = std::move(comm);
  s.buffers = std::move(buffers);
  s.scale = 1.0 / s.comm->size();
  for (auto& [name, p] : parameters) {
    TORCH_CHECK(p.defined() && p.requires_grad() && p.is_leaf(), "GradReducer: parameter '", name,
                "' must be a leaf tensor that requires grad");
    TORCH_CHECK(s.comm->backend() == "local" || p.device().type() == s.comm->device_type(), "GradReducer: parameter '",
                name, "' is on ", p.device(), " but the ", s.comm->backend(), " communicator takes ",
                s.comm->device_type(), " tensors (distributed.backend)");
    s.names.push_back(name);
    s.params.push_back(p);
  }
  s.layout = assign_grad_buckets(s.params, static_cast<int64_t>(options.first_bucket_mb * 1024 * 1024),
                                 static_cast<int64_t>(options.bucket_mb * 1024 * 1024));
  s.param_bucket.resize(s.params.size());
  s.param_offset.resize(s.params.size());
  for (size_t b = 0; b < s.layout.size(); ++b) {
    const auto& bucket = s.layout[b];
    s.flats.push_back(torch::zeros({bucket.numel}, torch::TensorOptions().dtype(bucket.dtype).device(bucket.device)));
    for (size_t k = 0; k < bucket.params.size(); ++k) {
      s.param_bucket[bucket.params[k]] = b;
      s.param_offset[bucket.params[k]] = bucket.offsets[k];
    }
    s.stats.bytes += bucket.numel * static_cast<int64_t>(c10::elementSize(bucket.dtype));
  }
  s.stats.buckets = static_cast<int64_t>(s.layout.size());
  s.make_aliases();
  s.ready.assign(s.params.size(), 0);
  s.pending.assign(s.layout.size(), 0);
  s.works.resize(s.layout.size());
  s.reset_step();
  std::weak_ptr<State> weak = state_;
  for (size_t i = 0; i < s.params.size(); ++i) {
    auto accumulator = torch::autograd::impl::grad_accumulator(s.params[i]);
    TORCH_CHECK(accumulator, "GradReducer: no gradient accumulator for '", s.names[i], "'");
    accumulator->add_post_hook(std::make_unique<ReadyHook>(weak, i));
    s.accumulators.push_back(std::move(accumulator));
  }
}

GradReducer::~GradReducer() {
  // In-flight collectives write into our buckets: let them land first.
  std::lock_guard<std::mutex> lock(state_->mutex);
  for (auto& w : state_->works) {
    if (w) {
      try {
        w->synchronize();
      } catch (...) {
      }
    }
  }
}

void GradReducer::broadcast_parameters(int root) {
  auto& s = *state_;
  auto& comm = *s.comm;
  // Every tensor's signature [dtype, ndim, d0..d7] for all ranks to compare.
  std::vector<std::pair<std::string, torch::Tensor>> all;
  for (size_t i = 0; i < s.params.size(); ++i) all.emplace_back("parameter '" + s.names[i] + "'", s.params[i]);
  for (const auto& [name, b] : s.buffers) all.emplace_back("buffer '" + name + "'", b);

  auto counts = torch::tensor({static_cast<int64_t>(s.params.size()), static_cast<int64_t>(s.buffers.size())},
                              torch::kLong);
  auto on_comm = [&](const torch::Tensor& t) {
    return comm.device_type() == torch::kCUDA ? t.to(torch::kCUDA) : t;
  };
  auto all_counts = comm.all_gather(on_comm(counts), "parameter count check").cpu();  // (world, 2)
  for (int r = 0; r < comm.size(); ++r) {
    if (!all_counts[r].equal(all_counts[root])) {
      std::ostringstream os;
      os << "GradReducer: rank " << r << " has " << all_counts[r][0].item<int64_t>() << " parameters and "
         << all_counts[r][1].item<int64_t>() << " buffers, rank " << root << " has "
         << all_counts[root][0].item<int64_t>() << " and " << all_counts[root][1].item<int64_t>()
         << " (different models or configs)";
      throw std::runtime_error(os.str());
    }
  }
  const int64_t n = static_cast<int64_t>(all.size());
  if (n > 0) {
    auto sig = torch::zeros({n, 2 + kMaxDims}, torch::kLong);  // (tensors, 10)
    auto acc = sig.accessor<int64_t, 2>();
    for (int64_t i = 0; i < n; ++i) {
      const auto& t = all[i].second;
      acc[i][0] = static_cast<int64_t>(t.scalar_type());
      acc[i][1] = t.dim();
      for (int64_t d = 0; d < t.dim(); ++d) {
        if (d < kMaxDims) acc[i][2 + d] = t.size(d);
        else acc[i][2 + kMaxDims - 1] = acc[i][2 + kMaxDims - 1] * 31 + t.size(d);
      }
    }
    auto sigs = comm.all_gather(on_comm(sig), "parameter shape check").cpu().contiguous();  // (world, tensors, 10)
    const int64_t* base = sigs.data_ptr<int64_t>();
    const int64_t stride = n * (2 + kMaxDims);
    for (int r = 0; r < comm.size(); ++r) {
      for (int64_t i = 0; i < n; ++i) {
        const int64_t* mine = base + r * stride + i * (2 + kMaxDims);
        const int64_t* ref = base + root * stride + i * (2 + kMaxDims);
        if (!std::equal(mine, mine + 2 + kMaxDims, ref)) {
          std::ostringstream os;
          os << "GradReducer: " << all[i].first << " (#" << i << ") is " << shape_string(mine) << " on rank " << r
             << " but " << shape_string(ref) << " on rank " << root << " (different models or configs)";
          throw std::runtime_error(os.str());
        }
      }
    }
  }
  torch::NoGradGuard no_grad;
  std::vector<launch::WorkPtr> works;
  for (auto& [name, t] : all) works.push_back(comm.broadcast_async(t.detach(), root, "initial " + name));
  for (auto& w : works) w->synchronize();
}

void GradReducer::broadcast_buffers(int root) {
  torch::NoGradGuard no_grad;
  std::vector<launch::WorkPtr> works;
  for (auto& [name, t] : state_->buffers) works.push_back(state_->comm->broadcast_async(t.detach(), root, "buffer " + name));
  for (auto& w : works) w->synchronize();
}

GradReducer::NoSyncGuard::NoSyncGuard(GradReducer& reducer) : reducer_(reducer), previous_(reducer.no_sync_enabled()) {
  reducer_.set_no_sync(true);
}

GradReducer::NoSyncGuard::~NoSyncGuard() { reducer_.set_no_sync(previous_); }

void GradReducer::set_no_sync(bool on) {
  std::lock_guard<std::mutex> lock(state_->mutex);
  if (on && !state_->no_sync) {
    TORCH_CHECK(state_->launched == 0 && std::count(state_->ready.begin(), state_->ready.end(), 1) == 0,
                "GradReducer: no_sync entered after a synchronized backward in the same step (call finalize() first)");
  }
  state_->no_sync = on;
}

bool GradReducer::no_sync_enabled() const {
  std::lock_guard<std::mutex> lock(state_->mutex);
  return state_->no_sync;
}

void GradReducer::set_grad_scale(double scale) {
  std::lock_guard<std::mutex> lock(state_->mutex);
  state_->scale = scale;
}

double GradReducer::grad_scale() const {
  std::lock_guard<std::mutex> lock(state_->mutex);
  return state_->scale;
}

void GradReducer::finalize() {
  auto& s = *state_;
  torch::NoGradGuard no_grad;
  std::lock_guard<std::mutex> lock(s.mutex);
  TORCH_CHECK(!s.no_sync, "GradReducer: finalize() inside no_sync(): the last backward of a step must synchronize");
  const auto start = std::chrono::steady_clock::now();
  // Parameters backward did not reach: their current gradient (from no_sync
  // micro-batches) or zeros, so their buckets still launch, in order.
  int64_t unused = 0;
  for (size_t b = 0; b < s.layout.size(); ++b) {
    for (size_t i : s.layout[b].params) {
      if (!s.ready[i]) {
        ++unused;
        s.mark_ready(i, /*from_hook=*/false);
      }
    }
  }
  const bool cuda = !s.layout.empty() && s.layout.front().device.is_cuda();
  std::optional<c10::Event> begin, end;
  if (cuda) {
    c10::impl::VirtualGuardImpl impl(c10::DeviceType::CUDA);
    begin.emplace(c10::DeviceType::CUDA, c10::EventFlag::BACKEND_DEFAULT);
    begin->record(impl.getStream(s.layout.front().device));
  }
  for (auto& w : s.works) w->wait();  // CUDA: the compute stream waits, not the host
  if (cuda) {
    c10::impl::VirtualGuardImpl impl(c10::DeviceType::CUDA);
    end.emplace(c10::DeviceType::CUDA, c10::EventFlag::BACKEND_DEFAULT);
    end->record(impl.getStream(s.layout.front().device));
  }
  const auto waited = std::chrono::steady_clock::now();
  // .grad() becomes a view of the reduced bucket (DDP's gradient_as_bucket_view): no copy back,
  // and clip_grad_norm / zero_grad work on the few buckets instead of every parameter.
  s.bind_all();
  s.stats.buckets_launched_in_backward = s.launched_in_backward;
  s.stats.unused_parameters = unused;
  if (cuda) {
    s.resolve_cuda_timing();
    if (!s.exposed_end) {  // keep the oldest unresolved span; the next one replaces it once resolved
      s.exposed_begin = std::move(begin);
      s.exposed_end = std::move(end);
      s.exposed_step = s.step;
    }
  } else {
    s.stats.exposed_ms = std::chrono::duration<double, std::milli>(waited - start).count();
    s.stats.step = s.step;
  }
  ++s.step;
  s.reset_step();
}

void GradReducer::zero_grad() {
  auto& s = *state_;
  torch::NoGradGuard no_grad;
  std::lock_guard<std::mutex> lock(s.mutex);
  for (auto& flat : s.flats) flat.zero_();
  s.bind_all();
}

torch::Tensor GradReducer::clip_grad_norm(double max_norm) {
  auto& s = *state_;
  torch::NoGradGuard no_grad;
  if (s.params.empty()) return torch::zeros({}, torch::kFloat);
  // After finalize() every .grad() is a view of its bucket and the buckets hold exactly the
  // gradients (no padding): norms and scaling per bucket.
  for (size_t i = 0; i < s.params.size(); ++i) {
    TORCH_CHECK(s.bound(i), "GradReducer: clip_grad_norm() needs finalize() first (the .grad() of '", s.names[i],
                "' is not its reduced bucket)");
  }
  std::vector<torch::Tensor> norms;
  for (const auto& flat : s.flats) norms.push_back(torch::linalg_vector_norm(flat, 2, {}, false, torch::kFloat));
  auto total = torch::linalg_vector_norm(torch::stack(norms), 2, {}, false, torch::kFloat);
  if (max_norm > 0) {
    const auto coef = torch::clamp_max(max_norm / (total + 1e-6), 1.0);
    for (auto& flat : s.flats) flat.mul_(coef.to(flat.scalar_type()));
  }
  return total;
}

GradReducerStats GradReducer::stats() {
  std::lock_guard<std::mutex> lock(state_->mutex);
  state_->resolve_cuda_timing();
  return state_->stats;
}

const std::vector<GradBucket>& GradReducer::buckets() const { return state_->layout; }

int64_t GradReducer::buckets_launched() const { return state_->launched.load(); }

bool GradReducer::bucket_started(size_t bucket) const {
  std::lock_guard<std::mutex> lock(state_->mutex);
  TORCH_CHECK(bucket < state_->works.size(), "GradReducer: no bucket ", bucket);
  const auto& w = state_->works[bucket];
  return w && w->is_started();
}

const std::vector<std::string>& GradReducer::parameter_names() const { return state_->names; }

}  // namespace chimera::trainer
