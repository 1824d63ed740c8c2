#include "launch/nccl_communicator.h"

#if defined(CHIMERA_HAS_CUDA) && defined(CHIMERA_HAS_NCCL)
#include <ATen/cuda/CUDAEvent.h>
#include <c10/cuda/CUDACachingAllocator.h>
#include <c10/cuda/CUDAGuard.h>

#include "launch/mpi_usable.h"

namespace chimera::launch {
namespace {

ncclDataType_t nccl_type(torch::ScalarType t) {
  switch (t) {
    case torch::kFloat: return ncclFloat32;
    case torch::kDouble: return ncclFloat64;
    case torch::kHalf: return ncclFloat16;
    case torch::kBFloat16: return ncclBfloat16;
    case torch::kInt: return ncclInt32;
    case torch::kLong: return ncclInt64;
    case torch::kByte: case torch::kBool: return ncclUint8;
    case torch::kChar: return ncclInt8;
    default: throw CollectiveError(std::string("nccl: unsupported dtype ") + c10::toString(t));
  }
}

ncclRedOp_t nccl_op(ReduceOp op) {
  switch (op) {
    case ReduceOp::kSum: return ncclSum;
    case ReduceOp::kAvg: return ncclAvg;
    case ReduceOp::kMax: return ncclMax;
    case ReduceOp::kMin: return ncclMin;
  }
  return ncclSum;
}

class NcclWork : public Work {
 public:
  NcclWork(uint64_t seq, int device, std::shared_ptr<at::cuda::CUDAEvent> end)
      : seq_(seq), device_(device), end_(std::move(end)) {}
  void wait() override { end_->block(c10::cuda::getCurrentCUDAStream(device_)); }
  void synchronize() override { end_->synchronize(); }
  bool is_completed() override { return end_->query(); }
  uint64_t seq() const override { return seq_; }

 private:
  uint64_t seq_;
  int device_;
  std::shared_ptr<at::cuda::CUDAEvent> end_;
};

}  // namespace

NcclCommunicator::NcclCommunicator(MPI_Comm parent, int device_index, const CommunicatorOptions& options,
                                   bool peer_queries)
    : device_(device_index), stream_(c10::cuda::getStreamFromPool(/*isHighPriority=*/true, device_index)) {
  c10::cuda::CUDAGuard guard(device_index);
  if (parent != MPI_COMM_NULL) {
    MPI_Comm_rank(parent, &rank_);
    MPI_Comm_size(parent, &size_);
  }
  ncclUniqueId id;
  if (rank_ == 0) check(ncclGetUniqueId(&id), "ncclGetUniqueId");
  if (parent != MPI_COMM_NULL) {
    MPI_Bcast(&id, sizeof(id), MPI_BYTE, 0, parent);
    if (peer_queries) MPI_Comm_dup(parent, &peer_comm_);
  }
  check(ncclCommInitRank(&comm_, size_, id, rank_), "ncclCommInitRank");
  CollectiveWatchdog::Options wd;
  wd.timeout_s = options.timeout_s;
  wd.rank = rank_;
  wd.world_size = size_;
  wd.backend = "nccl";
  wd.peer_comm = peer_comm_;
  if (peer_comm_ != MPI_COMM_NULL) wd.hosts = CollectiveWatchdog::host_names(peer_comm_);
  ncclComm_t comm = comm_;
  wd.before_abort = [comm] { ncclCommAbort(comm); };
  watchdog_ = std::make_unique<CollectiveWatchdog>(wd);
}

NcclCommunicator::~NcclCommunicator() { shutdown(); }

void NcclCommunicator::shutdown() {
  if (watchdog_) watchdog_->stop();
  watchdog_.reset();
  if (comm_) {
    ncclCommDestroy(comm_);
    comm_ = nullptr;
  }
  if (peer_comm_ != MPI_COMM_NULL && mpi_usable()) MPI_Comm_free(&peer_comm_);
  peer_comm_ = MPI_COMM_NULL;
}

void NcclCommunicator::check(ncclResult_t rc, const std::string& description) const {
  if (rc == ncclSuccess) return;
  throw CollectiveError("rank " + std::to_string(rank_) + ": " + description + " on nccl failed: " +
                        ncclGetErrorString(rc));
}

WorkPtr NcclCommunicator::launch(uint64_t seq, const std::string& description,
                                 const std::vector<torch::Tensor>& tensors,
                                 const std::function<ncclResult_t(cudaStream_t)>& call) {
  for (const auto& t : tensors) {
    if (!t.is_cuda() || t.get_device() != device_)
      throw CollectiveError("rank " + std::to_string(rank_) + ": " + description + ": nccl takes tensors on cuda:" +
                            std::to_string(device_) + " (got " + t.device().str() + ")");
  }
  TORCH_CHECK(comm_, "nccl communicator used after shutdown");
  std::lock_guard<std::mutex> lock(mutex_);
  c10::cuda::CUDAGuard guard(device_);
  // The collective reads what the compute stream wrote: order it after.
  at::cuda::CUDAEvent ready;
  ready.record(c10::cuda::getCurrentCUDAStream(device_));
  ready.block(stream_);
  check(call(stream_.stream()), description);
  // Keep the caching allocator from reusing the memory while NCCL uses it.
  for (const auto& t : tensors) c10::cuda::CUDACachingAllocator::recordStream(t.storage().data_ptr(), stream_);
  auto end = std::make_shared<at::cuda::CUDAEvent>();
  end->record(stream_);
  watchdog_->begin(seq, description, [end] { return end->query(); });
  return std::make_shared<NcclWork>(seq, device_, end);
}

WorkPtr NcclCommunicator::all_reduce_async(torch::Tensor tensor, ReduceOp op, const std::string& tag) {
  TORCH_CHECK(tensor.defined(), "all_reduce: undefined tensor");
  const uint64_t seq = next_seq();
  const std::string description = describe_collective("all_reduce", seq, tensor, to_string(op), tag);
  TORCH_CHECK(tensor.is_contiguous(), description, ": nccl needs a contiguous tensor");
  const auto type = nccl_type(tensor.scalar_type());
  return launch(seq, description, {tensor}, [&](cudaStream_t s) {
    return ncclAllReduce(tensor.data_ptr(), tensor.data_ptr(), tensor.numel(), type, nccl_op(op), comm_, s);
  });
}

WorkPtr NcclCommunicator::broadcast_async(torch::Tensor tensor, int root, const std::string& tag) {
  TORCH_CHECK(tensor.defined(), "broadcast: undefined tensor");
  const uint64_t seq = next_seq();
  const std::string description = describe_collective("broadcast", seq, tensor, "from " + std::to_string(root), tag);
  TORCH_CHECK(tensor.is_contiguous(), description, ": nccl needs a contiguous tensor");
  TORCH_CHECK(root >= 0 && root < size_, description, ": root outside the world of ", size_);
  return launch(seq, description, {tensor}, [&](cudaStream_t s) {
    return ncclBroadcast(tensor.data_ptr(), tensor.data_ptr(), tensor.numel() * tensor.element_size(), ncclUint8,
                         root, comm_, s);
  });
}

torch::Tensor NcclCommunicator::all_gather(const torch::Tensor& tensor, const std::string& tag) {
  TORCH_CHECK(tensor.defined(), "all_gather: undefined tensor");
  const uint64_t seq = next_seq();
  const std::string description = describe_collective("all_gather", seq, tensor, "", tag);
  torch::Tensor input = tensor.contiguous();
  std::vector<int64_t> shape{size_};
  shape.insert(shape.end(), tensor.sizes().begin(), tensor.sizes().end());
  torch::Tensor output = torch::empty(shape, tensor.options());
  launch(seq, description, {input, output}, [&](cudaStream_t s) {
    return ncclAllGather(input.data_ptr(), output.data_ptr(), input.numel() * input.element_size(), ncclUint8, comm_,
                         s);
  })->wait();
  return output;
}

void NcclCommunicator::barrier() {
  auto one = torch::ones({1}, torch::TensorOptions().device(torch::kCUDA, device_));
  all_reduce_async(one, ReduceOp::kSum, "barrier")->synchronize();
}

}  // namespace chimera::launch
#endif
