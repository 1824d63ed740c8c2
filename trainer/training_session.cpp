#include "trainer/training_session.h"

#include <torch/torch.h>

#include <cstdio>
#include <iostream>

#ifdef CHIMERA_HAS_CUDA
#include <c10/cuda/CUDACachingAllocator.h>
#endif

#include "checkpoints/checkpoint_store.h"
#include "checkpoints/checkpointer.h"
#include "checkpoints/folder_lock.h"
#include "common/clock.h"
#include "launch/signals.h"
#include "launch/world.h"
#include "models/attention.h"
#include "monitoring/monitor.h"
#include "trainer/config/config_diff.h"
#include "trainer/eval/accuracy.h"
#include "trainer/fused_adamw.h"
#include "trainer/grad_reducer.h"
#include "trainer/host_readback.h"
#include "trainer/optimizer.h"
#include "trainer/peak_flops.h"
#include "trainer/runtime.h"

namespace chimera::trainer {
namespace {

// checkpoints/ agrees through this (it must not depend on launch/).
checkpoints::Collective collective_over(launch::CommunicatorPtr comm) {
  checkpoints::Collective collective;
  collective.rank = comm->rank();
  collective.world_size = comm->size();
  if (comm->size() > 1) {
    collective.agree = [comm](bool ok) {
      auto flag = torch::tensor({ok ? 1 : 0}, torch::kInt32);
      comm->all_reduce(flag, launch::ReduceOp::kMin, "checkpoint-agree");
      return flag.item<int>() == 1;
    };
  }
  return collective;
}

// "; config changed since that checkpoint: train.batch_size 16 -> 8, ..." ("" when nothing did):
// a resume with other settings is allowed (a curriculum's next phase, a longer run), but said.
// checkpoint.resume is left out, it differs on every first resume.
std::string resumed_config_note(const config::Config& stored, const config::Config& now) {
  constexpr size_t kShown = 12;
  std::string note;
  size_t changed = 0;
  for (const auto& change : config::changed_keys(stored, now)) {
    if (change.key == "checkpoint.resume" || ++changed > kShown) continue;
    note += (changed == 1 ? "; config changed since that checkpoint: " : ", ") + change.key + " " + change.before +
            " -> " + change.after;
  }
  if (changed > kShown) note += " and " + std::to_string(changed - kShown) + " more";
  return note;
}

// The caching allocator's view of this rank's GPU (what the dashboard's GPU memory panel draws).
void report_gpu_memory(const torch::Device& device, monitoring::TrainingMetrics& metrics) {
#ifdef CHIMERA_HAS_CUDA
  if (!device.is_cuda()) return;
  const auto stats = c10::cuda::CUDACachingAllocator::getDeviceStats(device.index() < 0 ? 0 : device.index());
  const auto aggregate = static_cast<size_t>(c10::CachingAllocator::StatType::AGGREGATE);
  metrics.set_gpu_memory(static_cast<double>(stats.allocated_bytes[aggregate].current),
                         static_cast<double>(stats.reserved_bytes[aggregate].current));
#else
  (void)device;
  (void)metrics;
#endif
}

}  // namespace

TrainingSession::TrainingSession(const config::Config& config, SessionSetup setup, torch::nn::Module& module,
                                 std::string module_name)
    : config_(config),
      setup_(std::move(setup)),
      module_(module),
      module_name_(std::move(module_name)),
      device_(training_device(config.train)),
      guard_(config.train.max_bad_steps),
      started_(std::chrono::steady_clock::now()) {
  auto& world = launch::World::get();
  const auto comm_options = communicator_options(config.distributed);
  comm_ = world.new_communicator(comm_options, device_);
  cpu_comm_ = device_.is_cpu() ? comm_ : world.new_communicator(comm_options, torch::Device(torch::kCPU));
  launch::install_stop_handlers();

  budget_ = make_step_budget(setup_.train_episodes, config.train.batch_size, setup_.epochs, setup_.steps,
                             config.optim.warmup_epochs);
  schedule_ = std::make_unique<CosineSchedule>(config.optim.lr, config.optim.min_lr, budget_.warmup_steps,
                                               budget_.total_steps);
  optimizer_ = make_adamw(module_, config.optim);
  reducer_ = std::make_unique<GradReducer>(module_, comm_, GradReducerOptions::from_config(config.distributed));

  if (is_rank0()) lock_ = std::make_unique<checkpoints::FolderLock>(setup_.run_dir, "run folder");
  checkpoints::CheckpointerOptions checkpoint_options;
  checkpoint_options.run_dir = setup_.run_dir;
  checkpoint_options.keep = config.checkpoint.keep;
  checkpoint_options.async = config.checkpoint.async;
  checkpointer_ = std::make_unique<checkpoints::Checkpointer>(checkpoint_options, collective_over(cpu_comm_));

  monitor_ = start_monitor(config, *cpu_comm_, setup_.stage, config.checkpoint.every_steps);
  peak_flops_ = peak_flops_for(config.monitoring.peak_flops, device_name(device_));
  ProgressOptions progress;
  progress.stage = progress_name();
  progress.total_steps = budget_.total_steps;
  progress.log_every = config.train.log_every;
  progress.enabled = is_rank0();
  progress.stop_after_s = 60.0 * config.train.max_minutes;
  progress.shown_components = setup_.log_components;
  progress_ = std::make_unique<ProgressLog>(progress);
}

TrainingSession::~TrainingSession() = default;

int TrainingSession::rank() const { return comm_->rank(); }
int TrainingSession::world_size() const { return comm_->size(); }
monitoring::TrainingMetrics* TrainingSession::metrics() { return monitor_ ? &monitor_->metrics() : nullptr; }

std::optional<checkpoints::Checkpoint> TrainingSession::resume() {
  if (config_.checkpoint.resume.empty()) {
    // A fresh run here would mix its checkpoints with the earlier run's and prune those (keep).
    using checkpoints::CheckpointStore;
    const auto earlier = CheckpointStore::list(CheckpointStore::checkpoints_dir(setup_.run_dir));
    if (!earlier.empty()) {
      throw std::invalid_argument(setup_.run_dir.string() + " holds checkpoints of an earlier run (up to step " +
                                  std::to_string(earlier.back().step) +
                                  "): continue it with checkpoint.resume=auto, or train into another folder");
    }
  }
  auto checkpoint = checkpoints::CheckpointStore::resume(setup_.run_dir, config_.checkpoint.resume);
  if (!checkpoint) return std::nullopt;
  // On another world size the model, optimizer, step and the sampler's position (global: epoch and
  // batch of train.batch_size) carry over unchanged, and the per-rank state (RNG) comes from rank 0:
  // training draws its randomness per sample, not per rank (n ranks train as 1 does).
  const int written_by = checkpoint->manifest().world_size;
  restore_rank_ = written_by == world_size() ? rank() : 0;
  const auto stored = config::parse_config(checkpoint->config(), checkpoint->dir().string() + "/manifest.yaml config");
  if (module_name_ == "student") {
    // Another memory kind would only fail on parameter names below: say what is wrong.
    if (stored.model.student.kind != config_.model.student.kind) {
      throw std::invalid_argument(checkpoint->dir().string() +
                                  ": holds a student with model.student.kind=" + stored.model.student.kind +
                                  ", but this run has model.student.kind=" + config_.model.student.kind +
                                  " (use another output directory, or the same kind)");
    }
  }
  checkpoint->load_module(module_name_, module_);
  checkpoint->load_optimizer(module_name_, *optimizer_);
  checkpoint->rank_state(restore_rank_).rng.restore();
  start_step_ = checkpoint->step();
  if (is_rank0()) {
    std::cout << "[" << progress_name() << "] resumed from " << checkpoint->dir().string() << " at step " << start_step_
              << resumed_config_note(stored, config_) << "\n";
    if (written_by != world_size()) {
      std::cout << "[" << progress_name() << "] the checkpoint was written by " << written_by
                << " rank(s), this run has " << world_size()
                << ": same global batch and sampler position, each rank's RNG from rank 0's\n";
    }
  }
  return checkpoint;
}

bool TrainingSession::time_is_up() const {
  return config_.train.max_minutes > 0 && common::seconds_since(started_) >= 60.0 * config_.train.max_minutes;
}

void TrainingSession::save(int64_t steps_done, const std::function<void(checkpoints::SaveRequest&)>& add_state) {
  const auto start = std::chrono::steady_clock::now();
  require_finite_weights(steps_done);
  checkpoints::SaveRequest request;
  request.step = steps_done;
  request.epoch = epoch_of(steps_done);
  request.config = config::to_yaml(config_);
  request.modules = {{module_name_, &module_}};
  request.optimizers = {{module_name_, optimizer_.get()}};
  if (add_state) add_state(request);
  checkpointer_->save(request);
  if (monitor_) monitor_->metrics().on_checkpoint(common::seconds_since(start));
}

void TrainingSession::require_finite_weights(int64_t steps_done) const {
  // One host sync for all parameters; the name only when one is bad.
  const auto params = module_.named_parameters();
  std::vector<torch::Tensor> finite;
  for (const auto& p : params) finite.push_back(torch::isfinite(p.value()).all());
  if (finite.empty() || torch::stack(finite).all().item<bool>()) return;
  for (size_t i = 0; i < finite.size(); ++i) {
    if (finite[i].item<bool>()) continue;
    throw std::runtime_error(setup_.run_dir.string() + ": step " + std::to_string(steps_done) + ": parameter " +
                             params[i].key() + " holds non-finite values; a diverged run is not checkpointed");
  }
}

// A finished step whose numbers are still on their way to the host (HostReadback): checked,
// logged and counted once read, during the next step or before a checkpoint.
struct TrainingSession::PendingStep {
  PendingStep(StepReport host_fields, std::vector<std::string> component_names, const torch::Tensor& device_values)
      : report(std::move(host_fields)), names(std::move(component_names)), values(device_values) {}
  StepReport report;               // host-side fields filled; loss, components, grad norm follow
  std::vector<std::string> names;  // loss components, in the order of `values` after the loss
  HostReadback values;             // (names + 3,) float64: loss, components..., grad norm, skipped
  int64_t local_sequences = 0, local_frames = 0;
  double local_flops = 0;
};

void TrainingSession::resolve(PendingStep& pending) {
  const torch::Tensor& v = pending.values.values();  // host tensor: no device sync
  const auto* x = v.data_ptr<double>();
  StepReport& report = pending.report;
  const size_t n = pending.names.size();
  report.loss = x[0];
  for (size_t i = 0; i < n; ++i) report.components[pending.names[i]] = x[i + 1];
  report.grad_norm = x[n + 1];
  const bool skipped_on_device = x[n + 2] != 0;
  const bool applied = guard_.accept(report.loss, report.grad_norm, report.step - 1);  // throws when diverged
  TORCH_CHECK(applied != skipped_on_device, "internal: the device and the host disagree on skipping step ",
              report.step);
  if (!applied) optimizer_->undo_last_step();  // the device skipped it; the counts follow
  report.bad_steps = guard_.total_bad();
  progress_->on_step(report);
  if (monitor_) {
    monitoring::StepStats stats;
    stats.samples = pending.local_sequences;
    stats.frames = pending.local_frames;
    stats.loss_total = report.loss;
    if (report.components.count("rpe")) stats.loss_rpe = report.components["rpe"];
    if (report.components.count("mim")) stats.loss_mim = report.components["mim"];
    if (report.components.count("dist")) stats.loss_dist = report.components["dist"];
    stats.learning_rate = report.lr;
    stats.grad_norm = report.grad_norm;
    stats.step_seconds = report.step_s;
    stats.data_wait_seconds = report.data_wait_s;
    stats.allreduce_exposed_seconds = report.exposed_allreduce_s;
    stats.skipped = !applied;
    if (peak_flops_ > 0 && pending.local_flops > 0 && report.step_s > 0)
      stats.mfu = pending.local_flops / report.step_s / peak_flops_;
    monitor_->metrics().on_step(stats);
    monitor_->metrics().set_run_steps(report.step, budget_.total_steps);
    report_gpu_memory(device_, monitor_->metrics());
  }
}

bool TrainingSession::validate(int64_t steps_done) {
  module_.eval();
  const ValidationPoint point = validate_(steps_done);
  module_.train();
  bool plateau = false;
  if (curve_) {
    curve_->add(point);
    plateau = curve_->plateaued();
    const ValidationPoint& best = *curve_->best();
    const std::string& metric = curve_->metric();
    char line[256];
    std::snprintf(line, sizeof line,
                  "[%s] validation @%lld: L_RPE %.4g | 1m/10 %.1f 1m/90 %.1f 2m/90 %.1f %% | best %s %.4g @%lld",
                  progress_name().c_str(), static_cast<long long>(steps_done), point.rpe_loss, point.accuracy[0],
                  point.accuracy[1], point.accuracy[2], metric.c_str(), best.metric(metric),
                  static_cast<long long>(best.step));
    std::string text = line;
    if (config_.validation.patience > 0)
      text += " (" + std::to_string(curve_->since_best()) + "/" + std::to_string(config_.validation.patience) + ")";
    progress_->note(text);
  }
  if (monitor_) {
    std::map<std::string, double> accuracy;
    for (size_t k = 0; k < kThresholds.size(); ++k) accuracy[kThresholds[k].name] = point.accuracy[k] / 100.0;
    monitor_->metrics().set_validation(steps_done, point.rpe_loss, accuracy);
  }
  return launch::any_rank_flagged(*cpu_comm_, plateau);
}

std::string TrainingSession::plateau_note() const {
  if (!curve_ || !curve_->best()) return "";
  const ValidationPoint& best = *curve_->best();
  char note[128];
  std::snprintf(note, sizeof note, "best validation %s %.4g at step %lld", curve_->metric().c_str(),
                best.metric(curve_->metric()), static_cast<long long>(best.step));
  return note;
}

TrainingSession::Outcome TrainingSession::run(const std::function<StepOutput(int64_t step)>& compute,
                                              const std::function<void(checkpoints::SaveRequest&)>& add_state) {
  reducer_->broadcast_parameters();
  reducer_->broadcast_buffers();
  module_.train();
  if (monitor_) monitor_->metrics().set_run_steps(start_step_, budget_.total_steps);  // after resume()
  Outcome outcome = Outcome::kFinished;
  std::unique_ptr<PendingStep> pending;  // the last step, until its numbers are read
  const auto settle = [&] {
    if (pending) resolve(*pending);
    pending.reset();
  };
  bool plateau = false;
  if (validation_on()) {
    if (is_rank0()) {
      curve_ = std::make_unique<ValidationCurve>(setup_.run_dir / "validation.jsonl", config_.validation.metric,
                                                 config_.validation.patience, config_.validation.min_delta,
                                                 start_step_);
    }
    plateau = launch::any_rank_flagged(*cpu_comm_, curve_ && curve_->plateaued());  // a finished early stop
  }
  for (int64_t step = start_step_; step < budget_.total_steps && !plateau; ++step) {
    const auto step_start = std::chrono::steady_clock::now();
    schedule_->apply(*optimizer_, step);
    StepOutput out = compute(step);
    reducer_->finalize();
    // Everything below stays on the device until the next step reads it (no .item() here).
    const torch::Tensor grad_norm = reducer_->clip_grad_norm(config_.optim.clip_norm);

    // Global means of the loss components for the log, the metrics and the NaN decision,
    // which must be the same on every rank (the gradients, and so their norm, already are).
    std::vector<std::string> names;
    std::vector<torch::Tensor> values = {out.loss.detach().to(torch::kFloat64).reshape({1})};
    for (const auto& [name, value] : out.components) {
      names.push_back(name);
      values.push_back(value.detach().to(torch::kFloat64).reshape({1}));
    }
    auto stacked = torch::cat(values).to(device_);
    comm_->all_reduce(stacked, launch::ReduceOp::kAvg, "loss-log");
    const auto found_inf =
        torch::logical_not(torch::isfinite(stacked[0]) & torch::isfinite(grad_norm)).to(torch::kFloat32);

    settle();  // the previous step: its skip is final before this step's counts advance
    optimizer_->step_unless(found_inf);
    reducer_->zero_grad();
    const int64_t done = step + 1;

    StepReport report;
    report.step = done;
    report.lr = schedule_->at(step);
    report.sequences = out.sequences * world_size();
    report.frames = out.frames * world_size();
    report.data_wait_s = out.data_wait_s;
    report.step_s = common::seconds_since(step_start);
    report.exposed_allreduce_s = reducer_->stats().exposed_ms / 1000.0;
    pending = std::make_unique<PendingStep>(
        std::move(report), std::move(names),
        torch::cat({stacked, grad_norm.to(torch::kFloat64).reshape({1}), found_inf.to(torch::kFloat64).reshape({1})}));
    pending->local_sequences = out.sequences;
    pending->local_frames = out.frames;
    pending->local_flops = out.flops;

    // Ranks see signals and the clock at different moments: agree first.
    const bool stop = launch::any_rank_flagged(*cpu_comm_, launch::stop_requested() || time_is_up());
    const bool last = done == budget_.total_steps;
    if (validation_on() && (last || done % config_.validation.every_steps == 0)) {
      settle();  // its progress line first
      plateau = validate(done);
    }
    if (stop || last || plateau || done % config_.checkpoint.every_steps == 0) {
      settle();  // the checkpoint holds the step counts as they end up
      save(done, add_state);
    }
    if (stop && !last && !plateau) {
      outcome = Outcome::kStopped;
      break;
    }
  }
  settle();
  checkpointer_->wait();
  if (monitor_) {
    monitor_->end_run(outcome == Outcome::kFinished ? monitoring::RunEnd::kComplete : monitoring::RunEnd::kRequeue);
  }
  if (plateau) {
    progress_->finish("stopped at the validation plateau (" + plateau_note() + ")");
  } else {
    progress_->finish(outcome == Outcome::kFinished ? "finished " + std::to_string(budget_.total_steps) + " steps"
                                                    : "stopped with a checkpoint; resume with checkpoint.resume=auto");
  }
  return outcome;
}

}  // namespace chimera::trainer
