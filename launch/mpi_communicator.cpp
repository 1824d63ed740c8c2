#include "launch/mpi_communicator.h"

#include <climits>

#include "launch/mpi_usable.h"

namespace chimera::launch {
namespace {

// MPI has no half types and no MAX on bools: those travel as float / uint8.
torch::ScalarType wire_type(torch::ScalarType t) {
  switch (t) {
    case torch::kFloat: case torch::kDouble: case torch::kInt: case torch::kLong:
    case torch::kByte: case torch::kChar: case torch::kShort:
      return t;
    case torch::kBool: return torch::kByte;
    case torch::kHalf: case torch::kBFloat16: return torch::kFloat;
    default:
      throw CollectiveError(std::string("mpi: unsupported dtype ") + c10::toString(t));
  }
}

MPI_Datatype mpi_type(torch::ScalarType t) {
  switch (t) {
    case torch::kFloat: return MPI_FLOAT;
    case torch::kDouble: return MPI_DOUBLE;
    case torch::kInt: return MPI_INT32_T;
    case torch::kLong: return MPI_INT64_T;
    case torch::kByte: return MPI_UINT8_T;
    case torch::kChar: return MPI_INT8_T;
    case torch::kShort: return MPI_INT16_T;
    default: throw CollectiveError(std::string("mpi: no MPI type for ") + c10::toString(t));
  }
}

MPI_Op mpi_op(ReduceOp op) {
  switch (op) {
    case ReduceOp::kSum: case ReduceOp::kAvg: return MPI_SUM;
    case ReduceOp::kMax: return MPI_MAX;
    case ReduceOp::kMin: return MPI_MIN;
  }
  return MPI_SUM;
}

}  // namespace

class MpiCommunicator::MpiWork : public Work {
 public:
  MpiWork(uint64_t seq, std::string description) : seq_(seq), description_(std::move(description)) {}
  void wait() override {
    std::unique_lock<std::mutex> lock(mutex_);
    cv_.wait(lock, [&] { return done_; });
    if (error_) std::rethrow_exception(error_);
  }
  bool is_completed() override {
    std::lock_guard<std::mutex> lock(mutex_);
    return done_;
  }
  bool is_started() override { return started_.load(); }
  uint64_t seq() const override { return seq_; }

  void mark_started() { started_ = true; }
  void mark_done(std::exception_ptr error) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      done_ = true;
      error_ = error;
    }
    cv_.notify_all();
  }
  const std::string& description() const { return description_; }

 private:
  uint64_t seq_;
  std::string description_;
  std::mutex mutex_;
  std::condition_variable cv_;
  bool done_ = false;
  std::atomic<bool> started_{false};
  std::exception_ptr error_;
};

MpiCommunicator::MpiCommunicator(MPI_Comm parent, const CommunicatorOptions& options, bool peer_queries) {
  TORCH_CHECK(mpi_usable(), "MpiCommunicator: MPI is not initialized");
  MPI_Comm_dup(parent, &comm_);
  MPI_Comm_set_errhandler(comm_, MPI_ERRORS_RETURN);
  MPI_Comm_rank(comm_, &rank_);
  MPI_Comm_size(comm_, &size_);
  if (peer_queries) MPI_Comm_dup(parent, &peer_comm_);
  CollectiveWatchdog::Options wd;
  wd.timeout_s = options.timeout_s;
  wd.rank = rank_;
  wd.world_size = size_;
  wd.backend = "mpi";
  wd.peer_comm = peer_comm_;
  if (peer_queries) wd.hosts = CollectiveWatchdog::host_names(comm_);
  watchdog_ = std::make_unique<CollectiveWatchdog>(wd);
  worker_ = std::thread([this] { worker_loop(); });
}

MpiCommunicator::~MpiCommunicator() { shutdown(); }

void MpiCommunicator::shutdown() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (stop_ && !worker_.joinable()) return;
    stop_ = true;
  }
  cv_.notify_all();
  if (worker_.joinable()) worker_.join();
  if (watchdog_) watchdog_->stop();
  if (mpi_usable()) {
    if (comm_ != MPI_COMM_NULL) MPI_Comm_free(&comm_);
    if (peer_comm_ != MPI_COMM_NULL) MPI_Comm_free(&peer_comm_);
  }
  comm_ = peer_comm_ = MPI_COMM_NULL;
}

void MpiCommunicator::check(int rc, const std::string& description) const {
  if (rc == MPI_SUCCESS) return;
  char text[MPI_MAX_ERROR_STRING];
  int len = 0;
  MPI_Error_string(rc, text, &len);
  throw CollectiveError("rank " + std::to_string(rank_) + ": " + description + " on mpi failed: " +
                        std::string(text, len));
}

WorkPtr MpiCommunicator::enqueue(uint64_t seq, std::string description, std::function<void()> run) {
  auto work = std::make_shared<MpiWork>(seq, description);
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (stop_) throw CollectiveError("rank " + std::to_string(rank_) + ": " + description +
                                     " issued after the communicator was shut down");
    queue_.push_back(Task{work, std::move(description), std::move(run)});
  }
  cv_.notify_one();
  return work;
}

void MpiCommunicator::worker_loop() {
  torch::NoGradGuard no_grad;  // in-place ops on tensors that require grad (broadcast of parameters)
  for (;;) {
    Task task;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      cv_.wait(lock, [&] { return stop_ || !queue_.empty(); });
      if (queue_.empty()) return;  // stop_ and drained
      task = std::move(queue_.front());
      queue_.pop_front();
    }
    task.work->mark_started();
    watchdog_->begin(task.work->seq(), task.description);
    std::exception_ptr error;
    try {
      task.run();
    } catch (...) {
      error = std::current_exception();
    }
    watchdog_->finish(task.work->seq());
    task.work->mark_done(error);
  }
}

WorkPtr MpiCommunicator::all_reduce_async(torch::Tensor tensor, ReduceOp op, const std::string& tag) {
  TORCH_CHECK(tensor.defined(), "all_reduce: undefined tensor");
  const uint64_t seq = next_seq();
  std::string description = describe_collective("all_reduce", seq, tensor, to_string(op), tag);
  if (tensor.device().type() != torch::kCPU)
    throw CollectiveError("rank " + std::to_string(rank_) + ": " + description +
                          ": the mpi backend takes CPU tensors (use nccl for CUDA)");
  const auto wire = wire_type(tensor.scalar_type());
  return enqueue(seq, description, [this, tensor, op, wire, description]() mutable {
    // Reduce in a contiguous buffer of a type MPI knows; copy back if it is not `tensor` itself.
    torch::Tensor buf = tensor.is_contiguous() && wire == tensor.scalar_type() ? tensor
                                                                               : tensor.to(wire).contiguous();
    char* data = static_cast<char*>(buf.data_ptr());
    const int64_t n = buf.numel();
    const int64_t chunk = INT_MAX / 2;
    for (int64_t off = 0; off < n; off += chunk) {
      const int count = static_cast<int>(std::min(chunk, n - off));
      check(MPI_Allreduce(MPI_IN_PLACE, data + off * buf.element_size(), count, mpi_type(wire), mpi_op(op), comm_),
            description);
    }
    if (op == ReduceOp::kAvg) {
      if (torch::isFloatingType(wire)) buf.div_(size_);
      else buf.div_(size_, "floor");
    }
    if (!buf.is_same(tensor)) tensor.copy_(buf);
  });
}

WorkPtr MpiCommunicator::broadcast_async(torch::Tensor tensor, int root, const std::string& tag) {
  TORCH_CHECK(tensor.defined(), "broadcast: undefined tensor");
  const uint64_t seq = next_seq();
  std::string description = describe_collective("broadcast", seq, tensor, "from " + std::to_string(root), tag);
  if (root < 0 || root >= size_)
    throw CollectiveError("rank " + std::to_string(rank_) + ": " + description + ": root outside the world of " +
                          std::to_string(size_));
  if (tensor.device().type() != torch::kCPU)
    throw CollectiveError("rank " + std::to_string(rank_) + ": " + description + ": the mpi backend takes CPU tensors");
  return enqueue(seq, description, [this, tensor, root, description]() mutable {
    torch::Tensor buf = tensor.is_contiguous() ? tensor : tensor.contiguous();
    char* data = static_cast<char*>(buf.data_ptr());
    const int64_t n = buf.numel() * buf.element_size();  // bytes: any dtype
    for (int64_t off = 0; off < n; off += INT_MAX / 2) {
      const int count = static_cast<int>(std::min<int64_t>(INT_MAX / 2, n - off));
      check(MPI_Bcast(data + off, count, MPI_BYTE, root, comm_), description);
    }
    if (!buf.is_same(tensor)) tensor.copy_(buf);
  });
}

torch::Tensor MpiCommunicator::all_gather(const torch::Tensor& tensor, const std::string& tag) {
  TORCH_CHECK(tensor.defined(), "all_gather: undefined tensor");
  const uint64_t seq = next_seq();
  std::string description = describe_collective("all_gather", seq, tensor, "", tag);
  if (tensor.device().type() != torch::kCPU)
    throw CollectiveError("rank " + std::to_string(rank_) + ": " + description + ": the mpi backend takes CPU tensors");
  torch::Tensor input = tensor.contiguous();
  std::vector<int64_t> shape{size_};
  shape.insert(shape.end(), tensor.sizes().begin(), tensor.sizes().end());
  torch::Tensor output = torch::empty(shape, tensor.options());
  const int64_t bytes = input.numel() * input.element_size();
  if (bytes > INT_MAX) throw CollectiveError(description + ": larger than 2 GiB per rank");
  enqueue(seq, description, [this, input, output, bytes, description]() {
    check(MPI_Allgather(input.data_ptr(), static_cast<int>(bytes), MPI_BYTE, output.data_ptr(),
                        static_cast<int>(bytes), MPI_BYTE, comm_),
          description);
  })->wait();
  return output;
}

void MpiCommunicator::barrier() {
  const uint64_t seq = next_seq();
  std::string description = "barrier #" + std::to_string(seq);
  enqueue(seq, description, [this, description]() { check(MPI_Barrier(comm_), description); })->wait();
}

}  // namespace chimera::launch
