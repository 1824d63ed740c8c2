#include "trainer/bench/bench_util.h"

#include <ATen/SDPBackend.h>
#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <torch/torch.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>
#include <thread>

#ifdef CHIMERA_HAS_CUDA
#include <ATen/cuda/CUDAContext.h>
#include <c10/cuda/CUDACachingAllocator.h>
#endif

#include "common/resource_path.h"
#include "launch/local_communicator.h"
#include "trainer/grad_reducer.h"
#include "trainer/optimizer.h"
#include "trainer/runtime.h"

extern char** environ;

namespace chimera::bench {

c10::Device bench_device(const BenchArgs& args) {
  if (!args.device.empty() && args.device != "cpu" && args.device != "cuda")
    throw std::invalid_argument("bench --device must be cpu or cuda, got " + args.device);
  // --device overrides train.device; training_device then starts the world (cases that build
  // communicators need it), checks CUDA and selects the attention kernels, as in training.
  auto train = args.config.train;
  if (!args.device.empty()) train.device = args.device;
  return trainer::training_device(train);
}

bool uses_bf16(const BenchArgs& args, const c10::Device& device) { return args.config.train.bf16 && device.is_cuda(); }

void synchronize(const c10::Device& device) {
  if (device.is_cuda()) torch::cuda::synchronize(device.index() < 0 ? -1 : device.index());
}

std::vector<double> time_ms(const BenchArgs& args, const c10::Device& device, const std::function<void()>& fn) {
  for (int i = 0; i < args.warmup; ++i) fn();
  std::vector<double> samples;
  for (int i = 0; i < args.repeats; ++i) {
    synchronize(device);
    const auto t0 = std::chrono::steady_clock::now();
    fn();
    synchronize(device);
    samples.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  }
  return samples;
}

void reset_peak_memory(const c10::Device& device) {
#ifdef CHIMERA_HAS_CUDA
  if (device.is_cuda()) {
    synchronize(device);
    c10::cuda::CUDACachingAllocator::emptyCache();
    c10::cuda::CUDACachingAllocator::resetPeakStats(device.index() < 0 ? 0 : device.index());
  }
#else
  (void)device;
#endif
}

int64_t peak_memory_bytes(const c10::Device& device) {
#ifdef CHIMERA_HAS_CUDA
  if (device.is_cuda()) {
    synchronize(device);
    const auto stats = c10::cuda::CUDACachingAllocator::getDeviceStats(device.index() < 0 ? 0 : device.index());
    return stats.allocated_bytes[static_cast<size_t>(c10::CachingAllocator::StatType::AGGREGATE)].peak;
  }
#else
  (void)device;
#endif
  return 0;
}

std::string sdpa_kernel(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v, const at::Tensor& mask,
                        bool causal) {
  std::optional<at::Tensor> m;
  if (mask.defined()) m = mask;
  const int64_t choice = at::_fused_sdp_choice(q, k, v, m, 0.0, causal);
  switch (static_cast<at::SDPBackend>(choice)) {
    case at::SDPBackend::math: return "math";
    case at::SDPBackend::flash_attention: return "flash_attention";
    case at::SDPBackend::efficient_attention: return "efficient_attention";
    case at::SDPBackend::cudnn_attention: return "cudnn_attention";
    case at::SDPBackend::overrideable: return "overrideable";
    default: return "error";
  }
}

std::string sdpa_kernel_for(const c10::Device& device, bool bf16, int64_t batch, int64_t heads, int64_t tokens,
                            int64_t head_dim) {
  auto opts = torch::TensorOptions().device(device).dtype(bf16 ? torch::kBFloat16 : torch::kFloat32);
  auto q = torch::empty({batch, heads, tokens, head_dim}, opts);
  return sdpa_kernel(q, q, q);
}

Record& add_record(Report& report, const std::string& case_name, const BenchArgs& args, const c10::Device& device) {
  return report.add(case_name)
      .set("device", trainer::device_name(device))
      .set("dtype", std::string(uses_bf16(args, device) ? "bf16-autocast" : "float32"))
      .set("repeats", int64_t{args.repeats})
      .set("warmup", int64_t{args.warmup});
}

double set_step_throughput(Record& record, const std::vector<double>& samples, int64_t sequences, double flops,
                           const BenchArgs& args) {
  const double med = median(samples), sec = med * 1e-3;
  record.set("median_ms", med)
      .set("min_ms", *std::min_element(samples.begin(), samples.end()))
      .set("seq_per_s", sec > 0 ? static_cast<double>(sequences) / sec : 0.0)
      .set("flops_per_step", flops)
      .set("tflops", sec > 0 ? flops / sec / 1e12 : 0.0)
      .set("peak_flops", args.peak_flops)
      .set("mfu", sec > 0 ? flops / sec / args.peak_flops : 0.0);
  return med;
}

CountedStep::CountedStep(torch::nn::Module& module, const config::Config& config, const c10::Device& device)
    : module_(module), config_(config) {
  {
    torch::NoGradGuard no_grad;
    for (const auto& p : module.parameters()) saved_.push_back(p.detach().clone());
  }
  module.zero_grad(/*set_to_none=*/true);
  reducer_ = std::make_unique<trainer::GradReducer>(module, std::make_shared<launch::LocalCommunicator>(device.type()));
  optimizer_ = trainer::make_adamw(module, config.optim);
  // AdamW creates its state (exp_avg, exp_avg_sq) at the first step: do that one uncounted, as
  // every step of a run but the first finds it there (the weights are restored in finish()).
  {
    torch::NoGradGuard no_grad;
    for (auto& p : module.parameters()) {
      if (p.requires_grad()) p.mutable_grad() = torch::zeros_like(p);
    }
  }
  optimizer_->step();
  module.zero_grad(/*set_to_none=*/true);
  counter_.emplace();
}

CountedStep::~CountedStep() = default;

void CountedStep::mark(const std::string& phase) {
  const OpCounts now = counter_->counts();
  phases_.emplace_back(phase, now - last_);
  last_ = now;
}

void CountedStep::finish(Record& record) {
  reducer_->finalize();
  reducer_->clip_grad_norm(config_.optim.clip_norm);
  mark("grad_sync");
  optimizer_->step();
  reducer_->zero_grad();
  mark("optimizer");
  const OpCounts total = counter_->counts();
  counter_.reset();
  {
    torch::NoGradGuard no_grad;
    const auto params = module_.parameters();
    for (size_t i = 0; i < params.size(); ++i) params[i].copy_(saved_[i]);
  }
  module_.zero_grad(/*set_to_none=*/true);
  for (const auto& [phase, counts] : phases_) {
    record.set("aten_ops_" + phase, counts.ops).set("top_ops_" + phase, counts.top_summary(4));
  }
  record.set("aten_ops_per_step", total.ops)
      .set("aten_top_level_ops_per_step", total.top_level)
      .set("aten_leaf_ops_per_step", total.leaf)
      .set("aten_ops_in_autograd_nodes", total.in_backward)
      .set("autograd_nodes_per_step", total.backward_nodes)
      .set("sync_ops_per_step", total.syncs)
      .set("sync_ops", total.syncs ? total.sync_summary() : std::string("none"))
      .set("top_ops", total.top_summary(6));
}

std::vector<int64_t> or_default(const std::vector<int64_t>& values, std::vector<int64_t> fallback) {
  return values.empty() ? fallback : values;
}

int64_t weight_bytes(const torch::nn::Module& module, bool bf16) {
  int64_t bytes = 0;
  for (const auto& p : module.parameters()) {
    bytes += p.numel() * (bf16 && p.is_floating_point() ? 2 : static_cast<int64_t>(p.element_size()));
  }
  return bytes;
}

// ---- the PyTorch eager reference -------------------------------------------------------
namespace {

std::string join_ints(const std::vector<int64_t>& v) {
  std::string s;
  for (size_t i = 0; i < v.size(); ++i) s += (i ? "," : "") + std::to_string(v[i]);
  return s;
}

std::string temp_path(const std::string& stem) {
  const char* tmp = std::getenv("TMPDIR");
  std::string dir = tmp && *tmp ? tmp : "/tmp";
  return dir + "/chimera-bench-" + std::to_string(::getpid()) + "-" + stem;
}

// Removes the reference's scratch files however run_reference leaves (a failed spawn included).
struct ScratchFiles {
  std::vector<std::string> paths;
  ~ScratchFiles() {
    for (const auto& p : paths) ::unlink(p.c_str());
  }
};

std::string read_file(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string tail(const std::string& text, size_t n = 4000) { return text.size() > n ? text.substr(text.size() - n) : text; }

std::string last_line(const std::string& text) {
  size_t end = text.find_last_not_of(" \n\r\t");
  if (end == std::string::npos) return "(no output)";
  const size_t start = text.rfind('\n', end);
  return text.substr(start == std::string::npos ? 0 : start + 1, end + 1 - (start == std::string::npos ? 0 : start + 1));
}

int64_t int_field(const Record& r, const std::string& key, int64_t fallback) {
  const Value* v = r.find(key);
  if (!v) return fallback;
  if (const auto* i = std::get_if<int64_t>(v)) return *i;
  if (const auto* d = std::get_if<double>(v)) return static_cast<int64_t>(*d);
  return fallback;
}

double num_field(const Record& r, const std::string& key) {
  const Value* v = r.find(key);
  if (!v) return 0.0;
  if (const auto* d = std::get_if<double>(v)) return *d;
  if (const auto* i = std::get_if<int64_t>(v)) return static_cast<double>(*i);
  return 0.0;
}

}  // namespace

void run_reference(const std::string& case_name, const BenchArgs& args, const c10::Device& device, Report& report) {
  const std::string script = common::resource_path("bench/reference/bench_reference.py").string();
  const std::string config_path = temp_path("config.yaml"), out_path = temp_path("reference.json"),
                    log_path = temp_path("reference.log");
  const ScratchFiles scratch{{config_path, out_path, log_path}};
  {
    std::ofstream out(config_path, std::ios::trunc);
    out << config::to_yaml(args.config);
    if (!out) throw std::runtime_error(config_path + ": cannot write the resolved config for the reference");
  }
  // The measured points, exactly as this process measured them.
  std::vector<int64_t> batches, lengths;
  for (const Record& r : report.records()) {
    const Value* c = r.find("case");
    if (!c || std::get<std::string>(*c) != case_name) continue;
    const int64_t b = int_field(r, "batch", -1), t = int_field(r, "T", -1);
    if (b > 0 && std::find(batches.begin(), batches.end(), b) == batches.end()) batches.push_back(b);
    if (t > 0 && std::find(lengths.begin(), lengths.end(), t) == lengths.end()) lengths.push_back(t);
  }
  const char* chosen = std::getenv("CHIMERA_PYTHON");
  std::string python = chosen && *chosen ? chosen : CHIMERA_PYTHON;
  std::vector<std::string> argv_s = {python, script, "--case", case_name, "--config", config_path,
                                     "--device", device.is_cuda() ? "cuda" : "cpu", "--repeats",
                                     std::to_string(args.repeats), "--warmup", std::to_string(args.warmup),
                                     "--queries", std::to_string(args.queries), "--out", out_path};
  if (args.compile_reference) argv_s.push_back("--compile");
  if (!batches.empty()) argv_s.insert(argv_s.end(), {"--batch-sizes", join_ints(batches)});
  if (!lengths.empty()) argv_s.insert(argv_s.end(), {"--lengths", join_ints(lengths)});
  std::vector<char*> argv;
  for (auto& a : argv_s) argv.push_back(a.data());
  argv.push_back(nullptr);

  // On stderr (stdout is the JSON): a bench cut short by an outer timeout then says where it was.
  std::cerr << "bench: " << case_name << ": ours measured; the PyTorch reference runs now ("
            << (args.compile_reference ? "eager, then torch.compile" : "eager") << ")" << std::endl;
  const auto reference_start = std::chrono::steady_clock::now();
  // The reference needs the GPU memory this process holds: give back the cache first.
  reset_peak_memory(device);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, log_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&actions, STDOUT_FILENO, STDERR_FILENO);
  pid_t pid = 0;
  const int rc = posix_spawnp(&pid, python.c_str(), &actions, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  if (rc != 0) throw std::runtime_error("cannot run " + python + " for " + script + ": " + std::strerror(rc));
  int status = 0;
  while (waitpid(pid, &status, 0) < 0) {
    if (errno != EINTR) throw std::runtime_error(script + ": waitpid failed: " + std::strerror(errno));
  }
  const std::string log = read_file(log_path);
  std::cerr << "bench: " << case_name << ": reference finished in "
            << std::chrono::duration<double>(std::chrono::steady_clock::now() - reference_start).count() << " s"
            << std::endl;
  if (!(WIFEXITED(status) && WEXITSTATUS(status) == 0)) {
    throw std::runtime_error(script + " failed (status " + std::to_string(status) + "): " + last_line(log) + "\n" +
                             tail(log));
  }
  nlohmann::json parsed;
  try {
    parsed = nlohmann::json::parse(read_file(out_path));
  } catch (const std::exception& e) {
    throw std::runtime_error(out_path + ": the reference wrote no valid JSON (" + e.what() + "):\n" + tail(log));
  }

  std::vector<Record> theirs;
  for (const auto& item : parsed) {
    Record r;
    for (auto it = item.begin(); it != item.end(); ++it) {
      if (it.key() == "case") {
        r.set("case", case_name + "/reference");
      } else if (it.value().is_number_integer()) {
        r.set(it.key(), it.value().get<int64_t>());
      } else if (it.value().is_number()) {
        r.set(it.key(), it.value().get<double>());
      } else if (it.value().is_string()) {
        r.set(it.key(), it.value().get<std::string>());
      } else {
        r.set(it.key(), it.value().dump());
      }
    }
    theirs.push_back(std::move(r));
  }
  // Each of our records against the reference's eager record of its (batch, T) -> ref_*, and
  // against its compiled one -> compiled_ref_*.
  for (Record& ours : report.records()) {
    const Value* c = ours.find("case");
    if (!c || std::get<std::string>(*c) != case_name || !ours.find("median_ms")) continue;
    for (const std::string prefix : {"ref", "compiled_ref"}) {
      for (const Record& ref : theirs) {
        const Value* v = ref.find("variant");
        const bool compiled = v && std::get<std::string>(*v).rfind("compile", 0) == 0;
        if (compiled != (prefix == "compiled_ref") || int_field(ref, "batch", -1) != int_field(ours, "batch", -1) ||
            int_field(ref, "T", -1) != int_field(ours, "T", -1))
          continue;
        const double mine = num_field(ours, "median_ms"), ref_ms = num_field(ref, "median_ms");
        ours.set(prefix + "_median_ms", ref_ms);
        if (mine > 0 && ref_ms > 0) {
          ours.set("ratio_ours_over_" + prefix, mine / ref_ms).set("speedup_vs_" + prefix, ref_ms / mine);
        }
        const double mem = num_field(ours, "peak_mem_bytes"), ref_mem = num_field(ref, "peak_mem_bytes");
        if (ref.find("peak_mem_bytes")) ours.set(prefix + "_peak_mem_bytes", static_cast<int64_t>(ref_mem));
        if (mem > 0 && ref_mem > 0) ours.set("mem_ratio_ours_over_" + prefix, mem / ref_mem);
        break;
      }
    }
  }
  for (Record& r : theirs) report.records().push_back(std::move(r));
}

}  // namespace chimera::bench
