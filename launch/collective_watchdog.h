#pragma once
// Turns a hung collective into a job abort with a message, never a silent hang.
//
// Backends report each collective with begin(seq) / finish(seq). A thread checks
// that none runs longer than timeout_s; on expiry it asks every other rank
// (over a private MPI communicator, answered by their watchdog threads, which
// run even when the rank's main thread is stuck in compute) which collective it
// has entered, prints
//   chimera: rank 0 (host a): collective all_reduce #12 ... on mpi did not complete
//   within 3 s; late rank(s): 1 (has not entered it: last entered #11, idle; host b) ...
// and, when no rank of a host answers, "lost host(s): b (ranks 2, 3 did not answer)",
// to stderr, runs the backend's abort (ncclCommAbort) and calls MPI_Abort.
#include <mpi.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>
#include <array>

namespace chimera::launch {

class CollectiveWatchdog {
 public:
  struct Options {
    double timeout_s = 600;
    int rank = 0;
    int world_size = 1;
    std::string backend;
    // Private communicator for the "where are you?" queries; MPI_COMM_NULL
    // disables them (the message then cannot name the late rank).
    MPI_Comm peer_comm = MPI_COMM_NULL;
    // Host name of every rank (host_names()), so the message names the host of a late
    // rank; empty: hosts are not named.
    std::vector<std::string> hosts;
    // Runs before MPI_Abort (NCCL: ncclCommAbort so no kernel stays stuck).
    std::function<void()> before_abort;
  };

  // Every rank's host name, gathered over `comm` (collective: call it on every rank).
  static std::vector<std::string> host_names(MPI_Comm comm);

  explicit CollectiveWatchdog(Options options);
  ~CollectiveWatchdog();
  CollectiveWatchdog(const CollectiveWatchdog&) = delete;
  CollectiveWatchdog& operator=(const CollectiveWatchdog&) = delete;

  // The collective `seq` started. `poll` (optional) returns true once it is
  // done (NCCL: its end event); without it, finish() must be called.
  void begin(uint64_t seq, std::string description, std::function<bool()> poll = {});
  void finish(uint64_t seq);
  // Stops the thread; no MPI calls are made afterwards.
  void stop();

 private:
  struct Entry {
    std::string description;
    std::chrono::steady_clock::time_point start;
    std::function<bool()> poll;
  };
  void loop();
  void answer_queries();
  [[noreturn]] void on_timeout(uint64_t seq, const std::string& description);

  Options options_;
  std::mutex mutex_;
  std::condition_variable cv_;
  std::map<uint64_t, Entry> in_flight_;
  int64_t last_entered_ = -1;
  int64_t last_completed_ = -1;
  bool stop_ = false;
  std::deque<std::array<int64_t, 4>> send_buffers_;  // alive until MPI has sent them
  std::thread thread_;
};

}  // namespace chimera::launch
