#pragma once
// What every stage's process sets up before its own work, whether it trains (trainer/training_session.h),
// builds the target cache (trainer/cache/) or evaluates (trainer/eval/): this rank's device, the world's
// communicator settings, the stage's monitor, and the exit code a stopped run leaves for SLURM to requeue.
// Kept below the loops so the cache and eval need not include the training session or the reducer.
#include <torch/types.h>

#include <cstdint>
#include <memory>
#include <string>

#include "launch/communicator.h"

namespace chimera::config {
struct Config;
struct DistributedConfig;
struct TrainConfig;
}  // namespace chimera::config
namespace chimera::monitoring {
class Monitor;
}

namespace chimera::trainer {

// Exit code of a run that stopped early with a checkpoint (EX_TEMPFAIL): the
// SLURM scripts requeue on it and the next run resumes with checkpoint.resume=auto.
inline constexpr int kRequeueExitCode = 75;

// Initializes the world (once) and returns this rank's device for train.device
// (auto: its GPU when CUDA sees one, else CPU); selects train.attention_kernel's SDPA kernels.
// Models go there before the session.
torch::Device training_device(const config::TrainConfig& train);
// "NVIDIA H100 80GB HBM3" on CUDA, "cpu (N threads)" on CPU: what results and benchmarks record.
std::string device_name(const torch::Device& device);

// launch::CommunicatorOptions from distributed.* (backend, timeout_s).
launch::CommunicatorOptions communicator_options(const config::DistributedConfig& config);

// This rank's Monitor for `stage` (teacher|distill|pretrain|cache|eval), or null when
// monitoring.enabled is off; rank 0 lists every rank's endpoint, gathered over `comm`, in
// monitoring.sd_file. Collective: every rank of `comm` calls it. End a clean run with
// Monitor::end_run, which takes the targets down again.
std::unique_ptr<monitoring::Monitor> start_monitor(const config::Config& config, launch::Communicator& comm,
                                                   const std::string& stage, int64_t checkpoint_every_steps = 0);

}  // namespace chimera::trainer
