#pragma once
// Shared pieces of the model benchmarks (student-step, teacher-train, student-train, scaling):
// the device, synchronised timing, peak memory, which SDPA kernel runs, the fields every record
// carries, and the PyTorch-eager reference run (bench/reference/bench_reference.py).
//
// Timing: `time_ms` runs `fn` args.warmup times, then args.repeats times, each timed with
// torch::cuda::synchronize() before and after on CUDA (so the time is the GPU's), and returns
// the samples in milliseconds; records report their median.
// Memory: reset_peak_memory + peak_memory_bytes read the CUDA caching allocator's peak of
// allocated bytes (0 on CPU, where it is not tracked).
#include <ATen/core/Tensor.h>
#include <c10/core/Device.h>

#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "trainer/bench/bench_report.h"
#include "trainer/bench/op_counter.h"

namespace torch::nn {
class Module;
}
namespace torch::optim {
class AdamW;
}
namespace chimera::trainer {
class GradReducer;
}

namespace chimera::bench {

// args.device ("cpu" | "cuda"), else train.device (auto = CUDA when available); initialises
// launch::World either way.
c10::Device bench_device(const BenchArgs& args);
// Whether the models run under bf16 autocast: train.bf16 on a CUDA device.
bool uses_bf16(const BenchArgs& args, const c10::Device& device);
void synchronize(const c10::Device& device);

std::vector<double> time_ms(const BenchArgs& args, const c10::Device& device, const std::function<void()>& fn);

void reset_peak_memory(const c10::Device& device);
int64_t peak_memory_bytes(const c10::Device& device);

// Which kernel at::scaled_dot_product_attention picks for these inputs (at::_fused_sdp_choice):
// "flash_attention", "efficient_attention", "cudnn_attention", "math", ... On CPU: the fused CPU
// kernel ("flash_attention" is its name there too) or "math".
std::string sdpa_kernel(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v, const at::Tensor& mask = {},
                        bool causal = false);
// The kernel for self-attention of `tokens` tokens of width dim/heads (B = batch) in `dtype` on
// `device`, unmasked (what the teacher, ViT and Kinaema blocks run at fixed length).
std::string sdpa_kernel_for(const c10::Device& device, bool bf16, int64_t batch, int64_t heads, int64_t tokens,
                            int64_t head_dim);

// The fields every model record starts with: device, dtype, repeats, warmup.
Record& add_record(Report& report, const std::string& case_name, const BenchArgs& args, const c10::Device& device);

// The timing fields of a training-step record from its samples (ms) and the FLOPs of one step:
// median_ms, min_ms, seq_per_s (`sequences` per step), flops_per_step, tflops, peak_flops, mfu.
// Returns the median in ms.
double set_step_throughput(Record& record, const std::vector<double>& samples, int64_t sequences, double flops,
                           const BenchArgs& args);

// args.batch_sizes / args.lengths, or `fallback` when empty.
std::vector<int64_t> or_default(const std::vector<int64_t>& values, std::vector<int64_t> fallback);

// The parameter bytes of `module` in the compute dtype (bf16 = 2 bytes per value, else the
// stored element size): what one forward must read from memory at least.
int64_t weight_bytes(const torch::nn::Module& module, bool bf16);

// One extra, untimed training step whose ATen ops are counted (op_counter.h), with what
// TrainingSession::run adds to the stage's forward + backward at world size 1: the GradReducer's
// hooks (each gradient copied into its bucket during backward), finalize, clip_grad_norm
// (optim.clip_norm), AdamW (trainer/optimizer.h) step and zero_grad. The weights are restored
// afterwards, so later measurements start from the same model.
//
//   CountedStep counted(*model, args.config, device);
//   ...forward...;     counted.mark("forward");
//   loss.backward();   counted.mark("backward");
//   counted.finish(record);
//
// Record fields: aten_ops_<phase> and top_ops_<phase> for each mark, aten_ops_grad_sync (finalize + clip),
// aten_ops_optimizer (step + zero_grad), and over the whole step aten_ops_per_step (every
// dispatcher call, nested ones included), aten_top_level_ops_per_step, aten_leaf_ops_per_step
// (~ kernels, plus views), aten_ops_in_autograd_nodes, autograd_nodes_per_step,
// sync_ops_per_step (host waits on CUDA: item, nonzero, ...) with sync_ops naming them, and
// top_ops (the most frequent top-level ops).
class CountedStep {
 public:
  CountedStep(torch::nn::Module& module, const config::Config& config, const c10::Device& device);
  ~CountedStep();
  trainer::GradReducer& reducer() { return *reducer_; }
  // The ops since the previous mark (or the start) belong to `phase`.
  void mark(const std::string& phase);
  // Runs the session's part of the step (counted), stops counting, sets the fields, restores the weights.
  void finish(Record& record);

 private:
  torch::nn::Module& module_;
  const config::Config& config_;
  std::vector<at::Tensor> saved_;
  std::unique_ptr<trainer::GradReducer> reducer_;
  std::unique_ptr<torch::optim::AdamW> optimizer_;
  std::optional<OpCounter> counter_;
  OpCounts last_;
  std::vector<std::pair<std::string, OpCounts>> phases_;
};

// Runs bench/reference/bench_reference.py (interpreter: $CHIMERA_PYTHON, else the CHIMERA_PYTHON
// define) for `case_name` with the same resolved config, device and measured points, and merges
// its medians into `report`'s records of that case: for each record whose (batch, T) match,
// ref_median_ms, ratio_ours_over_ref = median_ms / ref_median_ms (lower is better) and
// speedup_vs_ref = 1 / ratio; with peak memory on both sides also ref_peak_mem_bytes and
// mem_ratio_ours_over_ref; with args.compile_reference the same against the reference's
// torch.compile record, prefixed compiled_ref (compiled_ref_median_ms, speedup_vs_compiled_ref,
// ...). The reference's own records are appended with case "<case>/reference".
void run_reference(const std::string& case_name, const BenchArgs& args, const c10::Device& device, Report& report);

}  // namespace chimera::bench
