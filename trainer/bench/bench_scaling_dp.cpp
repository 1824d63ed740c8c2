// `chimera bench scaling-dp`: data-parallel scaling of a whole training step (issue 12), run
// with one process per GPU under mpirun / srun (launch/mpirun.sh) or alone. Per stage
// (teacher: L_RPE + L_MIM at T; student: a distillation step of T steps in N segments) at a
// per-rank batch b (--batch-sizes, default train.batch_size) and T (--lengths, default 200):
//   alone     rank 0 runs the step (forward, backward, GradReducer over a local communicator,
//             clip, FusedAdamW) while the other ranks wait: the 1-GPU throughput;
//   together  every rank runs the same step with the GradReducer over the world communicator
//             (NCCL on GPU, MPI on CPU): throughput at G GPUs (global batch G*b) and the
//             exposed all-reduce time per step (GradReducerStats, median over the steps);
//   weak-scaling efficiency = seq/s(G) / (G * seq/s(1));
//   all-reduce bandwidth: the reducer's buckets (its layout, the step's gradient bytes)
//             all-reduced back to back against one all-reduce of a flat tensor of the same
//             bytes (what nccl-tests' all_reduce_perf measures), both as bus bandwidth
//             bytes * 2(G-1)/G / time.
// Step times are the slowest rank's median (the step is synchronous). Every rank measures;
// rank 0 prints. Inputs are random (trainer/bench/random_steps.h), already on the device.
#include <torch/torch.h>

#include <algorithm>

#include "launch/local_communicator.h"
#include "launch/world.h"
#include "models/model_stats.h"
#include "trainer/bench/bench_util.h"
#include "trainer/bench/random_steps.h"
#include "trainer/grad_reducer.h"
#include "trainer/runtime.h"
#include "trainer/model_factory.h"
#include "trainer/optimizer.h"

namespace chimera::bench {
namespace {

// One training step of a stage; `reducer` averages (and may overlap with) its backward.
using StepFn = std::function<void(trainer::GradReducer& reducer)>;

// The largest of every rank's value (a collective).
double max_over_ranks(launch::Communicator& comm, double value, const c10::Device& device) {
  auto t = torch::tensor({value}, torch::kFloat64).to(comm.device_type() == torch::kCUDA ? device : torch::kCPU);
  comm.all_reduce(t, launch::ReduceOp::kMax, "bench max");
  return t.cpu().item<double>();
}

struct Timed {
  double median_ms = 0;
  double exposed_ms = 0;                   // median exposed all-reduce per step
  std::vector<trainer::GradBucket> buckets;  // the reducer's layout
};

// Runs `step` (warm-up, then timed repeats) with a fresh reducer on `comm` and AdamW, as
// TrainingSession::run does per step: step, finalize, clip, optimizer step, zero_grad.
Timed time_steps(const BenchArgs& args, const c10::Device& device, torch::nn::Module& model, const StepFn& step,
                 const launch::CommunicatorPtr& comm) {
  trainer::GradReducer reducer(model, comm, trainer::GradReducerOptions::from_config(args.config.distributed));
  reducer.broadcast_parameters();
  auto optimizer = trainer::make_adamw(model, args.config.optim);
  std::vector<double> exposed;
  auto full_step = [&] {
    step(reducer);
    reducer.finalize();
    reducer.clip_grad_norm(args.config.optim.clip_norm);
    optimizer->step();
    reducer.zero_grad();
  };
  const auto samples = time_ms(args, device, [&] {
    full_step();
    exposed.push_back(reducer.stats().exposed_ms);
  });
  Timed out;
  out.median_ms = median(samples);
  out.buckets = reducer.buckets();
  // On CUDA an exposed time is known one step late (see GradReducerStats); drop warm-up ones.
  exposed.erase(exposed.begin(), exposed.begin() + std::min<size_t>(exposed.size(), args.warmup));
  out.exposed_ms = exposed.empty() ? 0.0 : median(exposed);
  return out;
}

// Median time (ms) of all-reducing `tensors` back to back (launch all, then wait for all).
double time_all_reduces(const BenchArgs& args, const c10::Device& device, launch::Communicator& comm,
                        std::vector<torch::Tensor>& tensors) {
  return median(time_ms(args, device, [&] {
    std::vector<launch::WorkPtr> works;
    for (auto& t : tensors) works.push_back(comm.all_reduce_async(t, launch::ReduceOp::kSum, "bench all-reduce"));
    for (auto& w : works) w->wait();
  }));
}

void measure_stage(const BenchArgs& args, const c10::Device& device, const std::string& stage, int64_t b, int64_t t,
                   Report& report) {
  auto& world = launch::World::get();
  const int g = world.size();
  auto comm = world.new_communicator(trainer::communicator_options(args.config.distributed), device);
  torch::manual_seed(0);
  std::shared_ptr<torch::nn::Module> model;
  StepFn step;
  if (stage == "teacher") {
    auto teacher = make_teacher(args.config, /*load_weights=*/false);
    teacher->to(device);
    teacher->train();
    auto loss = random_teacher_loss(teacher, device, uses_bf16(args, device), b, t, args.queries);
    step = [loss](trainer::GradReducer&) { loss().backward(); };
    model = teacher.ptr();
  } else {
    auto student = make_student(args.config, /*load_weights=*/false);
    student->to(device);
    student->train();
    auto run = random_student_step(student, args.config, device, b, t, args.queries);
    step = [run](trainer::GradReducer& reducer) { run(&reducer); };
    model = student.ptr();
  }
  // Both runs start from the same weights and optimizer state.
  std::vector<torch::Tensor> initial;
  for (const auto& p : model->parameters()) initial.push_back(p.detach().clone());
  auto restore = [&] {
    torch::NoGradGuard no_grad;
    const auto params = model->parameters();
    for (size_t i = 0; i < params.size(); ++i) params[i].copy_(initial[i]);
    model->zero_grad(/*set_to_none=*/true);
  };

  Timed alone;
  comm->barrier();
  if (world.is_rank0()) alone = time_steps(args, device, *model, step, std::make_shared<launch::LocalCommunicator>(device.type()));
  comm->barrier();
  restore();
  const Timed together = time_steps(args, device, *model, step, comm);
  restore();
  const double step_ms = max_over_ranks(*comm, together.median_ms, device);
  const double exposed_ms = max_over_ranks(*comm, together.exposed_ms, device);

  // Buckets of the reducer's layout, and one flat tensor of the same bytes.
  std::vector<torch::Tensor> buckets, flat;
  int64_t bytes = 0;
  for (const auto& bucket : together.buckets) {
    buckets.push_back(torch::ones({bucket.numel}, torch::TensorOptions().dtype(bucket.dtype).device(device)));
    bytes += bucket.numel * static_cast<int64_t>(c10::elementSize(bucket.dtype));
  }
  flat.push_back(torch::ones({bytes / static_cast<int64_t>(sizeof(float))}, torch::TensorOptions().device(device)));
  const double bucket_ms = max_over_ranks(*comm, time_all_reduces(args, device, *comm, buckets), device);
  const double flat_ms = max_over_ranks(*comm, time_all_reduces(args, device, *comm, flat), device);
  const double bus_factor = g > 1 ? 2.0 * (g - 1) / g : 0.0;
  auto busbw = [&](double ms) { return ms > 0 ? static_cast<double>(bytes) * bus_factor / (ms * 1e-3) / 1e9 : 0.0; };

  const double seq_1 = alone.median_ms > 0 ? 1e3 * static_cast<double>(b) / alone.median_ms : 0.0;
  const double seq_g = step_ms > 0 ? 1e3 * static_cast<double>(b * g) / step_ms : 0.0;
  add_record(report, "scaling-dp", args, device)
      .set("stage", stage)
      .set("world", int64_t{g})
      .set("backend", comm->backend())
      .set("batch_per_rank", b)
      .set("global_batch", b * g)
      .set("T", t)
      .set("params", models::count_parameters(*model))
      .set("alone_ms", alone.median_ms)
      .set("step_ms", step_ms)
      .set("seq_per_s_1", seq_1)
      .set("seq_per_s", seq_g)
      .set("efficiency", seq_1 > 0 ? seq_g / (g * seq_1) : 0.0)
      .set("exposed_allreduce_ms", exposed_ms)
      .set("exposed_fraction", step_ms > 0 ? exposed_ms / step_ms : 0.0)
      .set("grad_bytes", bytes)
      .set("buckets", static_cast<int64_t>(buckets.size()))
      .set("reducer_allreduce_ms", bucket_ms)
      .set("reducer_busbw_gbps", busbw(bucket_ms))
      .set("raw_allreduce_ms", flat_ms)
      .set("raw_busbw_gbps", busbw(flat_ms));
}

}  // namespace

void bench_scaling_dp(const BenchArgs& args, Report& report) {
  const auto device = bench_device(args);
  for (const std::string stage : {"teacher", "student"}) {
    for (int64_t b : or_default(args.batch_sizes, {args.config.train.batch_size})) {
      for (int64_t t : or_default(args.lengths, {200})) measure_stage(args, device, stage, b, t, report);
    }
  }
}

}  // namespace chimera::bench
