#pragma once
// Shared fixtures of the checkpoint tests: tiny hand-checkable modules, temp
// run folders, running a subprocess, and ranks simulated by threads.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <condition_variable>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <random>
#include <string>
#include <sys/wait.h>

#include "checkpoints/checkpointer.h"
#include "checkpoints/durable_file.h"

namespace chimera::checkpoints::testing {

namespace fs = std::filesystem;

// fc: Linear(3, hidden) -> head: Sequential(Linear(hidden, 2)); one buffer.
struct TinyNetImpl : torch::nn::Module {
  explicit TinyNetImpl(int64_t hidden = 4) {
    fc = register_module("fc", torch::nn::Linear(3, hidden));
    head = register_module("head", torch::nn::Sequential(torch::nn::Linear(hidden, 2)));
    count = register_buffer("count", torch::zeros({1}, torch::kInt64));
  }
  torch::Tensor forward(const torch::Tensor& x) { return head->forward(torch::tanh(fc->forward(x))); }
  torch::nn::Linear fc{nullptr};
  torch::nn::Sequential head{nullptr};
  torch::Tensor count;
};
TORCH_MODULE(TinyNet);

// One optimizer step on random data drawn from the global generator, so that
// an exact continuation needs the RNG state as well as the weights.
inline void train_step(TinyNet& net, torch::optim::Optimizer& opt) {
  auto x = torch::randn({5, 3});
  auto y = torch::randn({5, 2});
  opt.zero_grad();
  auto loss = torch::mse_loss(net->forward(x), y);
  loss.backward();
  opt.step();
  net->count.add_(1);
}

// A fresh folder under the system temp dir, removed at scope exit.
struct TempDir {
  fs::path path;
  explicit TempDir(const std::string& tag = "ckpt") {
    std::random_device rd;
    path = fs::temp_directory_path() / ("chimera-" + tag + "-" + std::to_string(rd()) + std::to_string(::getpid()));
    fs::create_directories(path);
  }
  ~TempDir() {
    std::error_code ec;
    durable::remove_tree(path, ec);  // not fs::remove_all: see durable_file.h
  }
};

inline SaveRequest make_request(int64_t step, TinyNet& net, torch::optim::Optimizer& opt) {
  SaveRequest r;
  r.step = step;
  r.epoch = step / 10;
  r.config = "train:\n  steps: 100\n  batch_size: 8\nmodel:\n  student:\n    dim: 4\n";
  r.modules = {{"net", net.get()}};
  r.optimizers = {{"net", &opt}};
  r.tensors["scheduler"] = torch::tensor({static_cast<double>(step)}, torch::kFloat64);
  r.blobs["teacher_cache_cursor"] = "cursor-" + std::to_string(step);
  r.rank_blobs["sampler"] = "position-" + std::to_string(step);
  return r;
}

// Saves step `step` of a fresh TinyNet(seed) + Adam into run_dir (single process).
inline void save_simple(const fs::path& run_dir, int64_t step, int64_t keep = 3, uint64_t seed = 0,
                        int64_t hidden = 4) {
  torch::manual_seed(seed);
  TinyNet net(hidden);
  torch::optim::Adam opt(net->parameters(), torch::optim::AdamOptions(1e-2));
  train_step(net, opt);
  Checkpointer ckpt({run_dir, keep, false, {}});
  ckpt.save(make_request(step, net, opt));
}

inline void flip_byte(const fs::path& file, std::streamoff offset) {
  std::fstream f(file, std::ios::in | std::ios::out | std::ios::binary);
  f.seekg(offset);
  char c = 0;
  f.get(c);
  f.seekp(offset);
  f.put(static_cast<char>(c ^ 0x5a));
}

// Runs a shell command; returns {exit status, stdout+stderr}.
inline std::pair<int, std::string> run_command(const std::string& command) {
  std::string output;
  FILE* pipe = ::popen((command + " 2>&1").c_str(), "r");
  if (!pipe) return {-1, "popen failed"};
  char buffer[4096];
  while (size_t n = std::fread(buffer, 1, sizeof(buffer), pipe)) output.append(buffer, n);
  const int status = ::pclose(pipe);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, output};
}

// N ranks simulated by threads: `agree` is a reusable barrier with an AND.
class ThreadGroup {
 public:
  explicit ThreadGroup(int size) : size_(size) {}
  bool agree(bool ok) {
    std::unique_lock<std::mutex> lock(mutex_);
    const int64_t generation = generation_;
    all_ = all_ && ok;
    if (++arrived_ == size_) {
      result_ = all_;
      all_ = true;
      arrived_ = 0;
      ++generation_;
      cv_.notify_all();
      return result_;
    }
    cv_.wait(lock, [&] { return generation_ != generation; });
    return result_;
  }
  Collective collective(int rank) {
    return Collective{rank, size_, [this](bool ok) { return agree(ok); }};
  }

 private:
  int size_;
  std::mutex mutex_;
  std::condition_variable cv_;
  int arrived_ = 0;
  int64_t generation_ = 0;
  bool all_ = true;
  bool result_ = true;
};

}  // namespace chimera::checkpoints::testing
