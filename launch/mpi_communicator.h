#pragma once
// CPU collectives over MPI. One communication thread per communicator runs the
// collectives in issue order (blocking MPI calls, which OpenMPI progresses far
// better than MPI_Iallreduce without a progress thread), so an all-reduce
// really runs while the caller keeps computing (the gradient reducer's overlap).
// Needs MPI_THREAD_MULTIPLE for the watchdog's peer queries; World asks for it.
#include <mpi.h>

#include <condition_variable>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <thread>

#include "launch/collective_watchdog.h"
#include "launch/communicator.h"

namespace chimera::launch {

class MpiCommunicator : public Communicator {
 public:
  // Collective over `parent` (MPI_Comm_dup): create communicators in the same
  // order on every rank. `peer_queries` needs MPI_THREAD_MULTIPLE.
  MpiCommunicator(MPI_Comm parent, const CommunicatorOptions& options, bool peer_queries);
  ~MpiCommunicator() override;

  int rank() const override { return rank_; }
  int size() const override { return size_; }
  std::string backend() const override { return "mpi"; }
  torch::DeviceType device_type() const override { return torch::kCPU; }

  WorkPtr all_reduce_async(torch::Tensor tensor, ReduceOp op, const std::string& tag) override;
  WorkPtr broadcast_async(torch::Tensor tensor, int root, const std::string& tag) override;
  torch::Tensor all_gather(const torch::Tensor& tensor, const std::string& tag) override;
  void barrier() override;

  // Stops both threads and frees the MPI communicators (before MPI_Finalize).
  void shutdown();

 private:
  class MpiWork;
  struct Task {
    std::shared_ptr<MpiWork> work;
    std::string description;
    std::function<void()> run;
  };
  WorkPtr enqueue(uint64_t seq, std::string description, std::function<void()> run);
  void worker_loop();
  void check(int rc, const std::string& description) const;

  MPI_Comm comm_ = MPI_COMM_NULL;
  MPI_Comm peer_comm_ = MPI_COMM_NULL;
  int rank_ = 0;
  int size_ = 1;
  std::mutex mutex_;
  std::condition_variable cv_;
  std::deque<Task> queue_;
  bool stop_ = false;
  std::unique_ptr<CollectiveWatchdog> watchdog_;
  std::thread worker_;
};

}  // namespace chimera::launch
