#pragma once
// Collectives over the ranks of a job (DESIGN.md §7). Two backends implement
// this interface: MpiCommunicator (CPU tensors, MPI) and NcclCommunicator (CUDA
// tensors, NCCL); LocalCommunicator is the world-size-1 case that needs no MPI.
//
// Rules every backend shares:
// - Collectives are issued in the same order on every rank; each one gets the
//   next sequence number (seq), which error and timeout messages quote.
// - Tensors are reduced in place and must stay alive (and untouched) until the
//   returned Work is waited on.
// - A collective that does not finish within timeout_s aborts the whole job
//   with a message naming this rank, the collective, and the late rank(s).
#include <torch/torch.h>

#include <atomic>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>

namespace chimera::launch {

enum class ReduceOp { kSum, kAvg, kMax, kMin };
std::string to_string(ReduceOp op);

// A collective failed (not a timeout: those abort the job).
class CollectiveError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct CommunicatorOptions {
  std::string backend = "auto";  // auto | nccl | mpi (auto: NCCL for a CUDA device, MPI for CPU)
  double timeout_s = 600;        // distributed.timeout_s
};

// One launched collective.
class Work {
 public:
  virtual ~Work() = default;
  // CPU backends block until done; NCCL makes the caller's current CUDA stream
  // wait (the host returns at once). Rethrows a failure with rank and collective.
  virtual void wait() = 0;
  // Blocks the host until the collective is done.
  virtual void synchronize() { wait(); }
  virtual bool is_completed() = 0;
  // True once the backend has actually started it (CPU: the communication
  // thread picked it up; NCCL: enqueued on its stream).
  virtual bool is_started() { return true; }
  virtual uint64_t seq() const = 0;
};
using WorkPtr = std::shared_ptr<Work>;

// A Work that was finished when created (world size 1).
class CompletedWork : public Work {
 public:
  explicit CompletedWork(uint64_t seq) : seq_(seq) {}
  void wait() override {}
  bool is_completed() override { return true; }
  uint64_t seq() const override { return seq_; }

 private:
  uint64_t seq_;
};

class Communicator {
 public:
  virtual ~Communicator() = default;

  virtual int rank() const = 0;
  virtual int size() const = 0;
  virtual std::string backend() const = 0;  // "local" | "mpi" | "nccl"
  // The device kind of the tensors this communicator takes (CPU for MPI).
  virtual torch::DeviceType device_type() const = 0;

  // In place: every rank ends with op over all ranks' `tensor`. (any shape)
  virtual WorkPtr all_reduce_async(torch::Tensor tensor, ReduceOp op, const std::string& tag = "") = 0;
  // In place: every rank ends with root's `tensor`.
  virtual WorkPtr broadcast_async(torch::Tensor tensor, int root, const std::string& tag = "") = 0;
  // (S...) -> (world, S...): rank r's tensor at index r. Blocking.
  virtual torch::Tensor all_gather(const torch::Tensor& tensor, const std::string& tag = "") = 0;
  virtual void barrier() = 0;

  // Blocking conveniences.
  void all_reduce(torch::Tensor tensor, ReduceOp op = ReduceOp::kSum, const std::string& tag = "") {
    all_reduce_async(std::move(tensor), op, tag)->synchronize();
  }
  void broadcast(torch::Tensor tensor, int root = 0, const std::string& tag = "") {
    broadcast_async(std::move(tensor), root, tag)->synchronize();
  }

  bool is_rank0() const { return rank() == 0; }
  // Collectives issued so far (the next one gets seq = issued()).
  uint64_t issued() const { return next_seq_.load(); }

 protected:
  uint64_t next_seq() { return next_seq_++; }

 private:
  std::atomic<uint64_t> next_seq_{0};
};
using CommunicatorPtr = std::shared_ptr<Communicator>;

// "all_reduce #12 sum float32[1024] (bucket 3)": how messages name a collective.
std::string describe_collective(const std::string& name, uint64_t seq, const torch::Tensor& tensor,
                                const std::string& extra, const std::string& tag);

}  // namespace chimera::launch
