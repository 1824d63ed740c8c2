#include "launch/signals.h"

#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <csignal>

namespace chimera::launch {
namespace {

std::atomic<int> g_signal{0};    // the first stop signal, 0 = none
std::atomic<int> g_sigterms{0};  // SIGTERMs caught so far
static_assert(std::atomic<int>::is_always_lock_free, "the handler must only touch lock-free atomics");

// write(2) of a string literal: async-signal-safe, unlike iostreams/printf.
template <size_t N>
void say(const char (&text)[N]) {
  ssize_t ignored = ::write(STDERR_FILENO, text, N - 1);
  (void)ignored;
}

extern "C" void on_stop_signal(int signal_number) {
  const int saved_errno = errno;
  int none = 0;
  const bool first = g_signal.compare_exchange_strong(none, signal_number);
  if (signal_number == SIGTERM) {
    const int count = g_sigterms.fetch_add(1) + 1;
    if (count >= kForcedSigtermCount) {
      say("chimera: SIGTERM for the third time: exiting now, without a checkpoint\n");
      struct sigaction default_action {};
      default_action.sa_handler = SIG_DFL;
      sigemptyset(&default_action.sa_mask);
      sigaction(SIGTERM, &default_action, nullptr);
      // SIGTERM is blocked while this handler runs: the default action (termination)
      // happens as soon as it returns.
      raise(SIGTERM);
      errno = saved_errno;
      return;
    }
    if (!first) {
      say("chimera: SIGTERM again: already stopping (checkpoint at the step boundary, then exit 75);"
          " a third SIGTERM or SIGKILL ends the process at once\n");
    }
  } else if (!first) {
    say("chimera: SIGUSR1 again: already stopping (checkpoint at the step boundary, then exit 75)\n");
  }
  if (first) {
    if (signal_number == SIGUSR1) {
      say("chimera: SIGUSR1: stop requested; training checkpoints at the next step boundary and exits 75\n");
    } else {
      say("chimera: SIGTERM: stop requested; training checkpoints at the next step boundary and exits 75\n");
    }
  }
  errno = saved_errno;
}

void catch_signal(int signal_number) {
  struct sigaction action {};
  action.sa_handler = on_stop_signal;
  sigemptyset(&action.sa_mask);
  action.sa_flags = SA_RESTART;
  sigaction(signal_number, &action, nullptr);
}

// SIGUSR1 from program load on (see signals.h): runs before main(), so before
// MPI_Init, the config, the data and the model, all of which can take seconds.
// A preemption signal in that window becomes a pending stop request instead
// of killing the process.
const bool g_usr1_caught_from_start = (catch_signal(SIGUSR1), true);

}  // namespace

void install_stop_handlers() {
  (void)g_usr1_caught_from_start;
  catch_signal(SIGTERM);
  catch_signal(SIGUSR1);
}

bool stop_requested() { return g_signal.load() != 0; }
int stop_signal() { return g_signal.load(); }
int sigterm_count() { return g_sigterms.load(); }
void request_stop(int signal_number) {
  int none = 0;
  g_signal.compare_exchange_strong(none, signal_number == 0 ? SIGTERM : signal_number);
}
void clear_stop_request() {
  g_signal.store(0);
  g_sigterms.store(0);
}

bool any_rank_flagged(Communicator& comm, bool flag) {
  // Ints so every backend can reduce them; CUDA communicators need a CUDA tensor.
  auto options = torch::TensorOptions().dtype(torch::kInt);
  if (comm.device_type() == torch::kCUDA) options = options.device(torch::kCUDA);
  auto t = torch::full({1}, flag ? 1 : 0, options);
  comm.all_reduce(t, ReduceOp::kMax, "any_rank_flagged");
  return t.item<int>() != 0;
}

}  // namespace chimera::launch
