#include "launch/collective_watchdog.h"

#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <sstream>
#include <vector>

#include "launch/mpi_usable.h"

namespace chimera::launch {
namespace {

constexpr int kQueryTag = 7101;
constexpr int kReplyTag = 7102;
constexpr std::chrono::seconds kAbortGrace{3};

std::string host_name() {
  char buf[256] = {0};
  if (gethostname(buf, sizeof(buf) - 1) != 0) return "?";
  return buf;
}

}  // namespace

std::vector<std::string> CollectiveWatchdog::host_names(MPI_Comm comm) {
  constexpr int kMax = 256;
  int size = 1;
  MPI_Comm_size(comm, &size);
  std::vector<char> mine(kMax, 0), all(static_cast<size_t>(kMax) * size, 0);
  const std::string me = host_name();
  me.copy(mine.data(), kMax - 1);
  MPI_Allgather(mine.data(), kMax, MPI_CHAR, all.data(), kMax, MPI_CHAR, comm);
  std::vector<std::string> hosts;
  for (int p = 0; p < size; ++p) hosts.emplace_back(all.data() + static_cast<size_t>(p) * kMax);
  return hosts;
}

CollectiveWatchdog::CollectiveWatchdog(Options options) : options_(std::move(options)) {
  thread_ = std::thread([this] { loop(); });
}

CollectiveWatchdog::~CollectiveWatchdog() { stop(); }

void CollectiveWatchdog::stop() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void CollectiveWatchdog::begin(uint64_t seq, std::string description, std::function<bool()> poll) {
  std::lock_guard<std::mutex> lock(mutex_);
  in_flight_[seq] = Entry{std::move(description), std::chrono::steady_clock::now(), std::move(poll)};
  last_entered_ = std::max<int64_t>(last_entered_, static_cast<int64_t>(seq));
}

void CollectiveWatchdog::finish(uint64_t seq) {
  std::lock_guard<std::mutex> lock(mutex_);
  in_flight_.erase(seq);
  last_completed_ = std::max<int64_t>(last_completed_, static_cast<int64_t>(seq));
}

void CollectiveWatchdog::answer_queries() {
  if (options_.peer_comm == MPI_COMM_NULL) return;
  for (;;) {
    int flag = 0;
    MPI_Status status;
    if (MPI_Iprobe(MPI_ANY_SOURCE, kQueryTag, options_.peer_comm, &flag, &status) != MPI_SUCCESS || !flag) return;
    int64_t query[4];
    MPI_Recv(query, 4, MPI_INT64_T, status.MPI_SOURCE, kQueryTag, options_.peer_comm, MPI_STATUS_IGNORE);
    std::array<int64_t, 4> reply{};
    {
      std::lock_guard<std::mutex> lock(mutex_);
      reply = {last_entered_, last_completed_, in_flight_.empty() ? -1 : static_cast<int64_t>(in_flight_.begin()->first),
               0};
      send_buffers_.push_back(reply);
    }
    MPI_Request request;
    MPI_Isend(send_buffers_.back().data(), 4, MPI_INT64_T, status.MPI_SOURCE, kReplyTag, options_.peer_comm,
              &request);
    MPI_Request_free(&request);
  }
}

void CollectiveWatchdog::loop() {
  const auto timeout = std::chrono::duration<double>(options_.timeout_s);
  const auto tick = std::chrono::duration<double>(std::clamp(options_.timeout_s / 20, 0.01, 0.1));
  std::unique_lock<std::mutex> lock(mutex_);
  while (!stop_) {
    cv_.wait_for(lock, tick);
    if (stop_) break;
    // Polled collectives (NCCL events) finish here.
    for (auto it = in_flight_.begin(); it != in_flight_.end();) {
      if (it->second.poll && it->second.poll()) {
        last_completed_ = std::max<int64_t>(last_completed_, static_cast<int64_t>(it->first));
        it = in_flight_.erase(it);
      } else {
        ++it;
      }
    }
    const auto now = std::chrono::steady_clock::now();
    for (const auto& [seq, entry] : in_flight_) {
      if (now - entry.start > timeout) {
        const uint64_t s = seq;
        const std::string description = entry.description;
        lock.unlock();
        on_timeout(s, description);
      }
    }
    lock.unlock();
    answer_queries();
    lock.lock();
  }
}

void CollectiveWatchdog::on_timeout(uint64_t seq, const std::string& description) {
  std::ostringstream os;
  os << "chimera: rank " << options_.rank << " (host " << host_name() << "): collective " << description << " on "
     << options_.backend << " did not complete within " << options_.timeout_s << " s (distributed.timeout_s)";
  const int world = options_.world_size;
  if (options_.peer_comm != MPI_COMM_NULL && world > 1 && mpi_usable()) {
    // Ask every other rank which collective it has entered; the ranks that have
    // not entered this one are the late ones.
    std::vector<std::array<int64_t, 4>> queries(world, {static_cast<int64_t>(seq), 0, 0, 0});
    for (int p = 0; p < world; ++p) {
      if (p == options_.rank) continue;
      MPI_Request request;
      MPI_Isend(queries[p].data(), 4, MPI_INT64_T, p, kQueryTag, options_.peer_comm, &request);
      MPI_Request_free(&request);
    }
    std::map<int, std::array<int64_t, 4>> replies;
    const double grace = std::clamp(options_.timeout_s * 0.25, 0.2, 2.0);
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(grace);
    while (std::chrono::steady_clock::now() < deadline && static_cast<int>(replies.size()) < world - 1) {
      answer_queries();
      int flag = 0;
      MPI_Status status;
      MPI_Iprobe(MPI_ANY_SOURCE, kReplyTag, options_.peer_comm, &flag, &status);
      if (flag) {
        std::array<int64_t, 4> reply{};
        MPI_Recv(reply.data(), 4, MPI_INT64_T, status.MPI_SOURCE, kReplyTag, options_.peer_comm, MPI_STATUS_IGNORE);
        replies[status.MPI_SOURCE] = reply;
      } else {
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
      }
    }
    auto host_of = [&](int p) {
      return p < static_cast<int>(options_.hosts.size()) ? options_.hosts[p] : std::string();
    };
    auto on_host = [&](int p) { return host_of(p).empty() ? std::string() : "; host " + host_of(p); };
    std::ostringstream late;
    int n_late = 0;
    // Per host: its ranks, and those of them that did not answer (a whole silent host is lost).
    std::map<std::string, std::pair<std::vector<int>, std::vector<int>>> by_host;
    for (int p = 0; p < world; ++p) {
      if (!host_of(p).empty()) by_host[host_of(p)].first.push_back(p);
      if (p == options_.rank) continue;
      auto it = replies.find(p);
      if (it == replies.end()) {
        late << (n_late++ ? "; " : "") << p << " (did not answer: dead or frozen" << on_host(p) << ")";
        if (!host_of(p).empty()) by_host[host_of(p)].second.push_back(p);
      } else if (it->second[0] < static_cast<int64_t>(seq)) {
        late << (n_late++ ? "; " : "") << p << " (has not entered it: last entered #" << it->second[0] << ", "
             << (it->second[2] >= 0 ? "waiting in #" + std::to_string(it->second[2]) : std::string("not in a collective"))
             << on_host(p) << ")";
      }
    }
    if (n_late) {
      os << "; late rank(s): " << late.str();
    } else {
      os << "; every rank entered it (the transport is stuck)";
    }
    std::ostringstream lost;
    int n_lost = 0;
    for (const auto& [host, ranks] : by_host) {
      if (ranks.second.empty() || ranks.second.size() != ranks.first.size()) continue;
      lost << (n_lost++ ? "; " : "") << host << " (rank" << (ranks.second.size() > 1 ? "s " : " ");
      for (size_t i = 0; i < ranks.second.size(); ++i) lost << (i ? ", " : "") << ranks.second[i];
      lost << " did not answer)";
    }
    if (n_lost) os << "; lost host(s): " << lost.str();
  } else if (world > 1) {
    os << "; the late rank is unknown (no MPI peer queries)";
  }
  os << ". Aborting the job.\n";
  std::fputs(os.str().c_str(), stderr);
  std::fflush(stderr);
  if (options_.before_abort) options_.before_abort();
  // MPI_Abort asks the launcher to end every rank and may wait on it; with a host gone, mpirun
  // waits for that host's daemon until TCP gives up (minutes), and this rank with it. It exits
  // on its own after kAbortGrace instead, so the survivors of a lost host do end in time.
  std::thread([] {
    std::this_thread::sleep_for(kAbortGrace);
    std::_Exit(1);
  }).detach();
  if (mpi_usable()) MPI_Abort(MPI_COMM_WORLD, 1);
  std::_Exit(1);
}

}  // namespace chimera::launch
