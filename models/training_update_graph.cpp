#include "models/training_update_graph.h"

#include <torch/csrc/autograd/custom_function.h>

#include <utility>

#include "models/generator_state.h"
#include "models/memories/memory_factory.h"
#include "models/step_autocast.h"

#ifdef CHIMERA_HAS_CUDA
#include <ATen/cuda/CUDAContext.h>
#include <ATen/cuda/CUDAGraph.h>
#include <c10/cuda/CUDAGuard.h>
#endif

namespace chimera::models {

using torch::autograd::AutogradContext;
using torch::autograd::variable_list;

namespace {

// The memory F and G run on with bf16 weights: a copy of `memory` whose matmul weights (Linear and
// GRUCell weights: autocast casts them to bf16 at every use anyway) are bf16 and whose other
// parameters (norms, biases, slot embeddings, M_0: used at fp32 by autocast) stay fp32. Under
// autocast it computes exactly what `memory` computes (the same bf16 values enter every matmul)
// without casting ~all the weights twice per step; the gradients w.r.t. the bf16 copies are the
// bf16 gradients autocast would cast up, accumulated in fp32.
std::shared_ptr<StudentMemoryImpl> bf16_weight_copy(const StudentMemoryOptions& options, const torch::Device& device) {
  // Building a module draws its random init from the CPU generator: restore it afterwards, so the
  // run's random stream (and a resumed run's) does not depend on when the copy was made.
  std::shared_ptr<StudentMemoryImpl> copy;
  {
    const CpuGeneratorRestorer keep_cpu_rng;
    copy = make_student_memory(options);
  }
  copy->to(device);
  torch::NoGradGuard no_grad;
  for (const auto& module : copy->modules(/*include_self=*/true)) {
    std::vector<torch::Tensor> weights;
    if (auto* linear = module->as<torch::nn::Linear>()) weights = {linear->weight};
    if (auto* cell = module->as<torch::nn::GRUCell>()) weights = {cell->weight_ih, cell->weight_hh};
    for (auto& w : weights) w.set_data(w.to(torch::kBFloat16));
  }
  return copy;
}

// The memory F and G run on with fp32 weights: a copy of `memory` whose parameters share the
// masters' storage (set_data: in-place optimizer steps show at once, nothing to refresh) but are
// leaves of their own. G's autograd::grad then reaches these fresh leaves, never the masters'
// AccumulateGrad nodes: those may be kept alive by an earlier graph or by gradient hooks (the
// GradReducer's) with the stream they were made on, and capturing G through them made the
// legacy stream depend on the capturing one (cudaErrorStreamCaptureImplicit, H200 2026-12-20).
std::shared_ptr<StudentMemoryImpl> aliasing_copy(const StudentMemoryImpl& memory, const StudentMemoryOptions& options,
                                                 const torch::Device& device) {
  std::shared_ptr<StudentMemoryImpl> copy;
  {
    const CpuGeneratorRestorer keep_cpu_rng;  // as bf16_weight_copy
    copy = make_student_memory(options);
  }
  copy->to(device);
  torch::NoGradGuard no_grad;
  auto params = copy->named_parameters();
  for (const auto& item : memory.named_parameters()) {
    auto* target = params.find(item.key());
    TORCH_CHECK(target, "TrainingUpdateGraph: the aliasing copy has no parameter ", item.key());
    target->set_data(item.value());
    target->requires_grad_(item.value().requires_grad());
  }
  auto buffers = copy->named_buffers();
  for (const auto& item : memory.named_buffers()) {
    auto* target = buffers.find(item.key());
    TORCH_CHECK(target, "TrainingUpdateGraph: the aliasing copy has no buffer ", item.key());
    target->set_data(item.value());
  }
  return copy;
}

}  // namespace

struct TrainingUpdateGraph::State : torch::CustomClassHolder {
  std::shared_ptr<StudentMemoryImpl> source;  // the model's memory (fp32 master weights)
  std::shared_ptr<StudentMemoryImpl> memory;  // what F and G run: the aliasing or the bf16-weight copy
  bool aliased = false;                       // memory shares source's storage (nothing to refresh)
  std::vector<torch::Tensor> sources;         // source's trainable parameters (gradients go here)
  std::vector<uint32_t> source_versions;      // their version counters at the last refresh
  TrainingUpdateGraphOptions options;
  torch::Device device{torch::kCPU};
  bool autocast = false;
  bool graphed = false;
  int64_t sinks_run = 0;             // GradientSink backwards so far: a token is good for one
  std::vector<torch::Tensor> params;  // memory's trainable parameters, in the order of `sources`
  torch::Tensor acc_flat;            // one fp32 buffer, zeroed in one op
  std::vector<torch::Tensor> acc;    // per parameter, views of acc_flat
  // Static buffers: graph inputs and outputs (on the eager path they hold the last values).
  torch::Tensor fwd_memory, fwd_prepared, fwd_out;                                  // F
  torch::Tensor bwd_memory, bwd_prepared, bwd_grad, grad_memory, grad_prepared;  // G
#ifdef CHIMERA_HAS_CUDA
  std::unique_ptr<at::cuda::CUDAGraph> fwd_graph, bwd_graph;
#endif

  // F on the static buffers.
  void forward_body() {
    torch::NoGradGuard no_grad;
    fwd_out.copy_(memory->update_prepared(fwd_memory, fwd_prepared));
  }

  // G on the static buffers: recompute with grad, then the vector-Jacobian product.
  void backward_body() {
    std::vector<torch::Tensor> grads;
    {
      torch::AutoGradMode grad_mode(true);
      auto m = bwd_memory.detach().requires_grad_(true);
      auto p = bwd_prepared.detach().requires_grad_(true);
      const auto y = memory->update_prepared(m, p);
      std::vector<torch::Tensor> wrt = {m, p};
      wrt.insert(wrt.end(), params.begin(), params.end());
      grads = torch::autograd::grad({y}, wrt, {bwd_grad}, /*retain_graph=*/false, /*create_graph=*/false,
                                    /*allow_unused=*/true);
    }
    torch::NoGradGuard no_grad;
    if (grads[0].defined()) grad_memory.copy_(grads[0]); else grad_memory.zero_();
    if (grads[1].defined()) grad_prepared.copy_(grads[1]); else grad_prepared.zero_();
    for (size_t k = 0; k < params.size(); ++k)
      if (grads[2 + k].defined()) acc[k].add_(grads[2 + k]);
  }

  torch::Tensor run_forward(const torch::Tensor& memory_in, const torch::Tensor& prepared_in) {
    torch::NoGradGuard no_grad;
    fwd_memory.copy_(memory_in, /*non_blocking=*/true);
    fwd_prepared.copy_(prepared_in, true);
#ifdef CHIMERA_HAS_CUDA
    if (graphed) {
      fwd_graph->replay();
      return fwd_out.clone();
    }
#endif
    StepAutocast scope(autocast, /*cache=*/false);
    forward_body();
    return fwd_out.clone();
  }

  std::pair<torch::Tensor, torch::Tensor> run_backward(const torch::Tensor& memory_in,
                                                       const torch::Tensor& prepared_in, const torch::Tensor& grad) {
    torch::NoGradGuard no_grad;
    bwd_memory.copy_(memory_in, true);
    bwd_prepared.copy_(prepared_in, true);
    bwd_grad.copy_(grad, true);
#ifdef CHIMERA_HAS_CUDA
    if (graphed) {
      bwd_graph->replay();
      return {grad_memory.clone(), grad_prepared.clone()};
    }
#endif
    // The autograd engine's thread has autocast off: the recompute sets it as the forward had it.
    StepAutocast scope(autocast, /*cache=*/false);
    backward_body();
    return {grad_memory.clone(), grad_prepared.clone()};
  }

  // With a weight copy: copies the master weights in (in place: the graphs stay valid) when
  // forced or when any version counter moved since the last copy (in-place writes bump them).
  void refresh_weights(bool force) {
    if (aliased) return;
    bool changed = force;
    for (size_t k = 0; k < sources.size() && !changed; ++k) changed = sources[k]._version() != source_versions[k];
    if (!changed) return;
    torch::NoGradGuard no_grad;
    for (size_t k = 0; k < sources.size(); ++k) {
      params[k].copy_(sources[k]);
      source_versions[k] = sources[k]._version();
    }
  }

  // The accumulated parameter gradients (zeros for a parameter update_prepared does not use, e.g.
  // Kinaema's M_0), and zeroed accumulators for the next backward.
  std::vector<torch::Tensor> take_gradients() {
    torch::NoGradGuard no_grad;
    std::vector<torch::Tensor> grads;
    for (const auto& a : acc) grads.push_back(a.clone());
    acc_flat.zero_();
    ++sinks_run;
    return grads;
  }

#ifdef CHIMERA_HAS_CUDA
  // Warm-up on a side stream (cuBLAS / SDPA workspaces and the allocator settle), then one
  // capture of each body, each graph with its own memory pool (F and G replay in any order).
  // Thread-local capture mode: the loader threads pin host memory (cudaHostAlloc) meanwhile,
  // which global mode would count as an illegal call during the capture; the autograd engine's
  // thread still records G's backward kernels, since capture follows the stream, not the thread.
  void capture() {
    const c10::cuda::CUDAGuard device_guard(device);
    torch::cuda::synchronize(device.index());
    auto side_stream = at::cuda::getStreamFromPool(/*isHighPriority=*/false, device.index());
    {
      const c10::cuda::CUDAStreamGuard stream_guard(side_stream);
      StepAutocast scope(autocast, /*cache=*/false);
      for (int64_t i = 0; i < options.warmup; ++i) {
        forward_body();
        backward_body();
      }
      side_stream.synchronize();
      fwd_graph = std::make_unique<at::cuda::CUDAGraph>();
      fwd_graph->capture_begin({0, 0}, cudaStreamCaptureModeThreadLocal);
      forward_body();
      fwd_graph->capture_end();
      bwd_graph = std::make_unique<at::cuda::CUDAGraph>();
      bwd_graph->capture_begin({0, 0}, cudaStreamCaptureModeThreadLocal);
      backward_body();
      bwd_graph->capture_end();
    }
    torch::cuda::synchronize(device.index());
    graphed = true;
  }
#endif
};

namespace {

using StatePtr = c10::intrusive_ptr<TrainingUpdateGraph::State>;

StatePtr state_of(AutogradContext* ctx) {
  return c10::static_intrusive_pointer_cast<TrainingUpdateGraph::State>(ctx->saved_data["state"].toCapsule());
}

// One recurrent update as an autograd node: forward replays F, backward replays G. The
// parameters are not inputs of this node (G accumulates their gradients itself); `token`, the
// output of the GradientSink that hands those gradients to autograd, is, so the sink runs after
// every update that used it.
class UpdateNode : public torch::autograd::Function<UpdateNode> {
 public:
  static variable_list forward(AutogradContext* ctx, StatePtr state, const torch::Tensor& memory,
                               const torch::Tensor& prepared, const torch::Tensor& token) {
    (void)token;  // only an edge to the sink
    ctx->set_materialize_grads(false);
    ctx->save_for_backward({memory, prepared});
    auto out = state->run_forward(memory, prepared);
    ctx->saved_data["state"] = c10::IValue::make_capsule(std::move(state));
    return {out};
  }

  static variable_list backward(AutogradContext* ctx, variable_list grad_outputs) {
    if (!grad_outputs[0].defined()) return {torch::Tensor(), torch::Tensor(), torch::Tensor(), torch::Tensor()};
    const auto saved = ctx->get_saved_variables();
    auto [grad_memory, grad_prepared] = state_of(ctx)->run_backward(saved[0], saved[1], grad_outputs[0]);
    return {torch::Tensor(), grad_memory, grad_prepared, torch::Tensor()};
  }
};

// Hands the accumulated parameter gradients to autograd: forward returns a token (a scalar that
// every UpdateNode takes as an input); backward, which the engine runs once all those nodes
// have run, returns the accumulators as the gradients of the parameters. They then reach
// .grad() through AccumulateGrad, summed with the parameters' other gradients (e.g. Kinaema's
// correction weight, also used by prepare_observations), and any gradient hook (the
// GradReducer's) fires as without graphs.
class GradientSink : public torch::autograd::Function<GradientSink> {
 public:
  static variable_list forward(AutogradContext* ctx, StatePtr state, at::TensorList params) {
    (void)params;  // only edges: their gradients are this node's outputs
    ctx->saved_data["state"] = c10::IValue::make_capsule(std::move(state));
    return {torch::zeros({}, params.front().options())};  // fp32, like the gradients it stands for
  }

  static variable_list backward(AutogradContext* ctx, variable_list grad_outputs) {
    (void)grad_outputs;  // the token's gradient is never used
    auto grads = state_of(ctx)->take_gradients();
    grads.insert(grads.begin(), torch::Tensor());  // the state slot
    return grads;
  }
};

}  // namespace

TrainingUpdateGraph::TrainingUpdateGraph(StudentModel model, const TrainingUpdateGraphOptions& options,
                                         const torch::Device& device, const torch::Tensor& memory_example,
                                         const torch::Tensor& prepared_example)
    : s_(c10::make_intrusive<State>()) {
  TORCH_CHECK(options.batch > 0 && options.warmup >= 0, "TrainingUpdateGraph: batch > 0, warmup >= 0");
  TORCH_CHECK(memory_example.defined() && memory_example.size(0) == options.batch && prepared_example.dim() == 2 &&
                  prepared_example.size(0) == options.batch,
              "TrainingUpdateGraph: memory (", options.batch, ", state...) and prepared (", options.batch,
              ", P) expected, got ", memory_example.sizes(), " and ", prepared_example.sizes());
  auto& s = *s_;
  s.source = model->memory_;
  s.options = options;
  s.device = device;
  s.autocast = options.bf16 && device.is_cuda();
  s.aliased = !(s.autocast && options.bf16_weights);
  s.memory = s.aliased ? aliasing_copy(*s.source, model->options.memory, device)
                       : bf16_weight_copy(model->options.memory, device);
  const auto source_params = s.source->named_parameters();
  const auto run_params = s.memory->named_parameters();
  TORCH_CHECK(source_params.size() == run_params.size(), "TrainingUpdateGraph: the weight copy has ",
              run_params.size(), " parameters, the memory ", source_params.size());
  int64_t numel = 0;
  for (size_t k = 0; k < source_params.size(); ++k) {
    const auto& p = source_params[k].value();
    if (!p.requires_grad()) continue;
    // "cuda" (no index) names the current device, where the parameters are "cuda:0" (seen on an H200).
    const bool on_device = p.device().type() == device.type() && (!device.has_index() || p.device() == device);
    TORCH_CHECK(p.scalar_type() == torch::kFloat32 && on_device,
                "TrainingUpdateGraph: the memory's parameters must be float32 on ", device, ", got ",
                p.scalar_type(), " on ", p.device());
    TORCH_CHECK(run_params[k].key() == source_params[k].key(), "TrainingUpdateGraph: weight copy parameter ",
                run_params[k].key(), " where the memory has ", source_params[k].key());
    s.sources.push_back(p);
    s.source_versions.push_back(p._version() + 1);  // != now: the first refresh copies
    s.params.push_back(run_params[k].value());
    numel += p.numel();
  }
  s.refresh_weights(/*force=*/true);
  s.acc_flat = torch::zeros({numel}, torch::TensorOptions().device(device).dtype(torch::kFloat32));
  int64_t offset = 0;
  for (const auto& p : s.sources) {
    s.acc.push_back(s.acc_flat.narrow(0, offset, p.numel()).view(p.sizes()));
    offset += p.numel();
  }
  torch::NoGradGuard no_grad;
  s.fwd_memory = memory_example.detach().to(device).clone();
  s.fwd_prepared = prepared_example.detach().to(device).clone();
  {
    // The output dtype follows the model (one eager update decides it).
    StepAutocast scope(s.autocast, /*cache=*/false);
    s.fwd_out = torch::empty_like(s.memory->update_prepared(s.fwd_memory, s.fwd_prepared));
  }
  s.bwd_memory = s.fwd_memory.clone();
  s.bwd_prepared = s.fwd_prepared.clone();
  s.bwd_grad = torch::zeros_like(s.fwd_out);
  s.grad_memory = torch::zeros_like(s.fwd_memory);
  s.grad_prepared = torch::zeros_like(s.fwd_prepared);
#ifdef CHIMERA_HAS_CUDA
  if (device.is_cuda() && options.use_graph) {
    s.capture();
    s.acc_flat.zero_();  // the warm-up's gradients
  }
#endif
}

TrainingUpdateGraph::~TrainingUpdateGraph() = default;

torch::Tensor TrainingUpdateGraph::update(const torch::Tensor& memory, const torch::Tensor& prepared) {
  auto& s = *s_;
  TORCH_CHECK(memory.sizes() == s.fwd_memory.sizes() && prepared.sizes() == s.fwd_prepared.sizes(),
              "TrainingUpdateGraph::update: memory ", s.fwd_memory.sizes(), " and prepared ", s.fwd_prepared.sizes(),
              " expected, got ", memory.sizes(), " and ", prepared.sizes());
  // A state or input of another dtype (e.g. fp32 M_0, later states as the model returns them) is
  // cast first, on the autograd tape, so the static buffers keep one dtype.
  const auto m = memory.scalar_type() == s.fwd_memory.scalar_type() ? memory : memory.to(s.fwd_memory.scalar_type());
  const auto p =
      prepared.scalar_type() == s.fwd_prepared.scalar_type() ? prepared : prepared.to(s.fwd_prepared.scalar_type());
  const bool grad_path = torch::GradMode::is_enabled() && (m.requires_grad() || p.requires_grad() || !s.params.empty());
  // One sink per backward: a new token once the last one's sink has run.
  const bool new_backward = grad_path && !s.params.empty() && (!token_.defined() || token_generation_ != s.sinks_run);
  // The weights can only have changed since the last backward: copy them in at each new one
  // whatever the version counters say (a fused optimizer kernel may write without bumping them;
  // the copy is one small pass over the memory's weights per rollout piece).
  s.refresh_weights(/*force=*/new_backward);
  if (!grad_path) return s.run_forward(m, p);
  if (new_backward) {
    token_ = GradientSink::apply(s_, at::TensorList(s.sources))[0];
    token_generation_ = s.sinks_run;
  }
  return UpdateNode::apply(s_, m, p, token_)[0];
}

bool TrainingUpdateGraph::graphed() const { return s_->graphed; }

// ---- any batch size ---------------------------------------------------------------------

TrainingRollout::TrainingRollout(StudentModel model, const torch::Device& device, bool bf16, bool use_graph,
                                 bool bf16_weights)
    : model_(std::move(model)), device_(device), bf16_(bf16), use_graph_(use_graph), bf16_weights_(bf16_weights) {}

TrainingRollout::~TrainingRollout() = default;

torch::Tensor TrainingRollout::update(const torch::Tensor& memory, const torch::Tensor& prepared) {
  const int64_t batch = memory.size(0);
  auto it = graphs_.find(batch);
  if (it == graphs_.end()) {
    TrainingUpdateGraphOptions o;
    o.batch = batch;
    o.bf16 = bf16_;
    o.use_graph = use_graph_;
    o.bf16_weights = bf16_weights_;
    it = graphs_.emplace(batch, std::make_unique<TrainingUpdateGraph>(model_, o, device_, memory, prepared)).first;
  }
  last_ = it->second.get();
  return last_->update(memory, prepared);
}

bool TrainingRollout::graphed() const { return last_ && last_->graphed(); }

}  // namespace chimera::models
