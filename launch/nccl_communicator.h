#pragma once
// CUDA collectives over NCCL (compiled only with CHIMERA_HAS_CUDA and
// CHIMERA_HAS_NCCL). The unique id goes from rank 0 to the others over MPI; the
// collectives run on the communicator's own CUDA stream, ordered after the
// caller's compute stream by an event, and Work::wait() makes the caller's
// current stream wait for them (the host does not block). The watchdog polls
// each collective's end event and calls ncclCommAbort before MPI_Abort on a
// timeout.
#include <mpi.h>

#include "launch/communicator.h"

#if defined(CHIMERA_HAS_CUDA) && defined(CHIMERA_HAS_NCCL)
#include <c10/cuda/CUDAStream.h>
#include <nccl.h>

#include <functional>
#include <memory>
#include <mutex>

#include "launch/collective_watchdog.h"

namespace chimera::launch {

class NcclCommunicator : public Communicator {
 public:
  // Collective over `parent` (every rank must call it, in the same order);
  // `parent` may be MPI_COMM_NULL for a world of one process without MPI.
  NcclCommunicator(MPI_Comm parent, int device_index, const CommunicatorOptions& options, bool peer_queries);
  ~NcclCommunicator() override;

  int rank() const override { return rank_; }
  int size() const override { return size_; }
  std::string backend() const override { return "nccl"; }
  torch::DeviceType device_type() const override { return torch::kCUDA; }

  WorkPtr all_reduce_async(torch::Tensor tensor, ReduceOp op, const std::string& tag) override;
  WorkPtr broadcast_async(torch::Tensor tensor, int root, const std::string& tag) override;
  torch::Tensor all_gather(const torch::Tensor& tensor, const std::string& tag) override;
  void barrier() override;

  // Stops the watchdog and destroys the NCCL communicator.
  void shutdown();

 private:
  // Runs `call` on stream_ after the caller's current stream, records the end.
  WorkPtr launch(uint64_t seq, const std::string& description, const std::vector<torch::Tensor>& tensors,
                 const std::function<ncclResult_t(cudaStream_t)>& call);
  void check(ncclResult_t rc, const std::string& description) const;

  ncclComm_t comm_ = nullptr;
  MPI_Comm peer_comm_ = MPI_COMM_NULL;
  int rank_ = 0;
  int size_ = 1;
  int device_ = 0;
  c10::cuda::CUDAStream stream_;
  std::mutex mutex_;  // NCCL calls on one communicator must not interleave
  std::unique_ptr<CollectiveWatchdog> watchdog_;
};

}  // namespace chimera::launch
#endif
