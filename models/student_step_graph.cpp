#include "models/student_step_graph.h"

#include <optional>

#include "models/inference_copy.h"
#include "models/memories/kinaema.h"
#include "models/step_autocast.h"

#ifdef CHIMERA_HAS_CUDA
#include <ATen/cuda/CUDAContext.h>
#include <ATen/cuda/CUDAEvent.h>
#include <ATen/cuda/CUDAGraph.h>
#include <c10/cuda/CUDAGuard.h>
#endif

namespace chimera::models {

struct StudentStepGraph::State {
  StudentModel source{nullptr};          // the caller's model
  StudentModel model{nullptr};           // what the step runs on: source, or its bf16 inference copy
  std::shared_ptr<KinaemaImpl> kinaema;  // projected_obs
  StudentStepGraphOptions options;
  torch::Device device{torch::kCPU};
  bool autocast = false;
  bool graphed = false;
  // Static buffers (graph inputs/outputs); on the eager path they hold the last values.
  torch::Tensor input, odometry, goals, memory, pose;
#ifdef CHIMERA_HAS_CUDA
  std::unique_ptr<at::cuda::CUDAGraph> graph;
  std::optional<c10::cuda::CUDAStream> goal_stream;  // options.overlap_goals on CUDA
#endif

  torch::Tensor next_memory() {
    if (options.projected_obs) return kinaema->update_projected(memory, input);
    const auto obs = options.encode_frame ? model->obs_encoder_->forward(input, odometry) : input;
    return model->update(memory, obs);
  }
  // The step on the static buffers: memory <- update(memory, obs(input)); pose <- decode.
  void body() {
    torch::NoGradGuard no_grad;
#ifdef CHIMERA_HAS_CUDA
    if (goal_stream) return overlapped_body();
#endif
    memory.copy_(next_memory());
    if (options.queries > 0) pose.copy_(model->decode(memory, goals));
  }
#ifdef CHIMERA_HAS_CUDA
  // body() with the goals encoded on goal_stream: fork (the goal stream waits for the inputs
  // copied on the current stream), encode the goals there while the current stream encodes the
  // frame and updates M, join before the decode. Under capture the events make the two chains
  // parallel branches of one graph.
  void overlapped_body() {
    const auto main = c10::cuda::getCurrentCUDAStream(device.index());
    at::cuda::CUDAEvent fork, join;
    fork.record(main);
    fork.block(*goal_stream);
    torch::Tensor goal_tokens;
    {
      const c10::cuda::CUDAStreamGuard on_goal_stream(*goal_stream);
      goal_tokens = model->encode_goals(goals);  // (B, Q, P, D)
    }
    memory.copy_(next_memory());
    join.record(*goal_stream);
    join.block(main);
    goal_tokens.record_stream(main);  // made on the goal stream, last used on this one
    pose.copy_(model->decode_tokens(memory, goal_tokens));
  }
#endif
};

StudentStepGraph::StudentStepGraph(StudentModel model, const StudentStepGraphOptions& options,
                                   const torch::Device& device, StudentModel copy)
    : s_(std::make_unique<State>()) {
  TORCH_CHECK(options.batch > 0 && options.queries >= 0 && options.warmup >= 0,
              "StudentStepGraph: batch > 0, queries >= 0, warmup >= 0");
  auto& s = *s_;
  s.source = std::move(model);
  s.options = options;
  s.device = device;
  const bool bf16 = options.bf16 && device.is_cuda();
  if (bf16 && options.bf16_weights) {
    s.model = copy ? std::move(copy) : inference_copy(s.source, device, torch::kBFloat16);
  } else {
    s.model = s.source;
    s.autocast = bf16;
  }
  if (options.projected_obs) {
    s.kinaema = std::dynamic_pointer_cast<KinaemaImpl>(s.model->memory_);
    TORCH_CHECK(s.kinaema && !options.encode_frame,
                "StudentStepGraph: projected_obs needs a kinaema memory and encode_frame = false");
  }
  const auto& mo = s.model->options;
  const int64_t b = options.batch, side = mo.obs.vit.image_size;
  // Static buffers in the parameter dtype of the model it runs on (autocast casts inside).
  const auto dtype = s.model->parameters().front().scalar_type();
  const auto f = torch::TensorOptions().device(device).dtype(dtype);
  if (options.encode_frame) {
    s.input = torch::zeros({b, 3, side, side}, f);
  } else if (options.projected_obs) {
    // In the dtype project() gives (bf16 under autocast), so the step sees what update() would.
    StepAutocast autocast(s.autocast, /*cache=*/false);
    torch::NoGradGuard no_grad;
    const auto probe = s.kinaema->project_observations(torch::zeros({1, mo.obs.out_dim()}, f));
    s.input = torch::zeros({b, mo.memory.dim}, f.dtype(probe.scalar_type()));
  } else {
    s.input = torch::zeros({b, mo.obs.out_dim()}, f);
  }
  if (options.encode_frame) s.odometry = torch::zeros({b, mo.obs.odom_in}, f);
  if (options.queries > 0) s.goals = torch::zeros({b, options.queries, 3, side, side}, f);
  s.memory = s.model->init_memory(b).to(f).clone();
  {
    // Output dtypes follow the model (bf16 under autocast): one eager step decides them.
    StepAutocast autocast(s.autocast, /*cache=*/false);
    torch::NoGradGuard no_grad;
    const auto next = s.next_memory();
    s.memory = torch::empty_like(next).copy_(s.model->init_memory(b));
    if (options.queries > 0) s.pose = torch::empty_like(s.model->decode(next, s.goals));
  }
#ifdef CHIMERA_HAS_CUDA
  if (device.is_cuda() && options.overlap_goals && options.queries > 0)
    s.goal_stream = at::cuda::getStreamFromPool(/*isHighPriority=*/false, device.index());
  if (device.is_cuda() && options.use_graph) {
    const c10::cuda::CUDAGuard device_guard(device);
    torch::cuda::synchronize(device.index());
    auto side_stream = at::cuda::getStreamFromPool(/*isHighPriority=*/false, device.index());
    {
      const c10::cuda::CUDAStreamGuard stream_guard(side_stream);
      StepAutocast autocast(s.autocast, /*cache=*/false);
      for (int64_t i = 0; i < options.warmup; ++i) s.body();
      side_stream.synchronize();
      s.graph = std::make_unique<at::cuda::CUDAGraph>();
      s.graph->capture_begin();
      s.body();
      s.graph->capture_end();
    }
    torch::cuda::synchronize(device.index());
    s.graphed = true;
    s.memory.copy_(s.model->init_memory(b));
  }
#endif
}

StudentStepGraph::~StudentStepGraph() = default;

void StudentStepGraph::reset(const torch::Tensor& memory) {
  TORCH_CHECK(memory.sizes() == s_->memory.sizes(), "StudentStepGraph::reset: memory must be ", s_->memory.sizes(),
              ", got ", memory.sizes());
  torch::NoGradGuard no_grad;
  s_->memory.copy_(memory, /*non_blocking=*/true);
}

const torch::Tensor& StudentStepGraph::step(const torch::Tensor& input, const torch::Tensor& odometry,
                                            const torch::Tensor& goals) {
  auto& s = *s_;
  torch::NoGradGuard no_grad;
  TORCH_CHECK(input.sizes() == s.input.sizes(), "StudentStepGraph::step: input must be ", s.input.sizes(), ", got ",
              input.sizes());
  s.input.copy_(input, /*non_blocking=*/true);
  if (s.options.encode_frame) {
    TORCH_CHECK(odometry.defined() && odometry.sizes() == s.odometry.sizes(),
                "StudentStepGraph::step: odometry must be ", s.odometry.sizes());
    s.odometry.copy_(odometry, true);
  }
  if (s.options.queries > 0) {
    TORCH_CHECK(goals.defined() && goals.sizes() == s.goals.sizes(), "StudentStepGraph::step: goals must be ",
                s.goals.sizes());
    s.goals.copy_(goals, true);
  }
#ifdef CHIMERA_HAS_CUDA
  if (s.graphed) {
    s.graph->replay();
    return s.options.queries > 0 ? s.pose : s.memory;
  }
#endif
  StepAutocast autocast(s.autocast, /*cache=*/true);
  s.body();
  return s.options.queries > 0 ? s.pose : s.memory;
}

torch::Tensor StudentStepGraph::project(const torch::Tensor& obs) {
  auto& s = *s_;
  TORCH_CHECK(s.options.projected_obs, "StudentStepGraph::project: needs options.projected_obs");
  torch::NoGradGuard no_grad;
  StepAutocast autocast(s.autocast, /*cache=*/true);
  return s.kinaema->project_observations(obs.to(s.device, s.input.scalar_type()));
}

void StudentStepGraph::refresh_weights() {
  if (!s_->model.ptr() || s_->model.ptr() == s_->source.ptr()) return;
  refresh_inference_copy(s_->model, s_->source);
}

const torch::Tensor& StudentStepGraph::memory() const { return s_->memory; }
bool StudentStepGraph::graphed() const { return s_->graphed; }
const StudentStepGraphOptions& StudentStepGraph::options() const { return s_->options; }
const StudentModel& StudentStepGraph::runner() const { return s_->model; }

// ---- rollouts ---------------------------------------------------------------------------

StudentRollout::StudentRollout(StudentModel model, const torch::Device& device, bool bf16, bool use_graph,
                               bool bf16_weights)
    : model_(std::move(model)), device_(device), bf16_(bf16), use_graph_(use_graph), bf16_weights_(bf16_weights) {}

StudentRollout::~StudentRollout() = default;

StudentStepGraph& StudentRollout::graph_for(int64_t batch) {
  auto it = graphs_.find(batch);
  if (it == graphs_.end()) {
    StudentStepGraphOptions o;
    o.batch = batch;
    o.bf16 = bf16_;
    o.bf16_weights = bf16_weights_;
    o.use_graph = use_graph_;
    o.projected_obs = std::dynamic_pointer_cast<KinaemaImpl>(model_->memory_) != nullptr;
    auto graph = std::make_unique<StudentStepGraph>(model_, o, device_, copy_);
    if (graph->runner().ptr() != model_.ptr()) copy_ = graph->runner();  // shared by later batch sizes
    it = graphs_.emplace(batch, std::move(graph)).first;
  }
  return *it->second;
}

namespace {
// The step input for every t: õ_t, or for Kinaema its projection, all T at once.
torch::Tensor step_inputs(StudentStepGraph& g, const torch::Tensor& obs) {
  return g.options().projected_obs ? g.project(obs) : obs;
}
}  // namespace

std::vector<torch::Tensor> StudentRollout::run(const torch::Tensor& obs, const torch::Tensor& memory0,
                                               int64_t keep_every) {
  TORCH_CHECK(obs.dim() == 3, "StudentRollout: obs must be (B, T, obs_dim), got ", obs.sizes());
  TORCH_CHECK(keep_every >= 1, "StudentRollout: keep_every must be >= 1");
  auto& g = graph_for(obs.size(0));
  g.reset(memory0);
  const auto inputs = step_inputs(g, obs);
  const auto dtype = memory0.scalar_type();  // the memories come back in the caller's dtype
  const int64_t t_len = obs.size(1);
  std::vector<torch::Tensor> out = {g.memory().to(dtype, /*non_blocking=*/false, /*copy=*/true)};
  for (int64_t t = 0; t < t_len; ++t) {
    const auto& m = g.step(inputs.select(1, t));
    if ((t + 1) % keep_every == 0 || t + 1 == t_len) out.push_back(m.to(dtype, false, /*copy=*/true));
  }
  return out;
}

torch::Tensor StudentRollout::final_memory(const torch::Tensor& obs, const torch::Tensor& memory0) {
  TORCH_CHECK(obs.dim() == 3, "StudentRollout: obs must be (B, T, obs_dim), got ", obs.sizes());
  auto& g = graph_for(obs.size(0));
  g.reset(memory0);
  const auto inputs = step_inputs(g, obs);
  for (int64_t t = 0; t < obs.size(1); ++t) g.step(inputs.select(1, t));
  return g.memory().to(memory0.scalar_type(), false, /*copy=*/true);
}

void StudentRollout::refresh_weights() {
  if (copy_) refresh_inference_copy(copy_, model_);
}

}  // namespace chimera::models
