#include "launch/signals.h"

#include <atomic>
#include <csignal>

namespace chimera::launch {
namespace {

std::atomic<int> g_signal{0};
static_assert(std::atomic<int>::is_always_lock_free, "the handler must only touch lock-free atomics");

extern "C" void on_stop_signal(int signal_number) {
  g_signal.store(signal_number);
  if (signal_number == SIGTERM) std::signal(SIGTERM, SIG_DFL);  // a second SIGTERM ends the process
}

}  // namespace

void install_stop_handlers() {
  struct sigaction action {};
  action.sa_handler = on_stop_signal;
  sigemptyset(&action.sa_mask);
  action.sa_flags = SA_RESTART;
  sigaction(SIGTERM, &action, nullptr);
  sigaction(SIGUSR1, &action, nullptr);
}

bool stop_requested() { return g_signal.load() != 0; }
int stop_signal() { return g_signal.load(); }
void request_stop(int signal_number) { g_signal.store(signal_number == 0 ? SIGTERM : signal_number); }
void clear_stop_request() { g_signal.store(0); }

bool any_rank_flagged(Communicator& comm, bool flag) {
  // Ints so every backend can reduce them; CUDA communicators need a CUDA tensor.
  auto options = torch::TensorOptions().dtype(torch::kInt);
  if (comm.device_type() == torch::kCUDA) options = options.device(torch::kCUDA);
  auto t = torch::full({1}, flag ? 1 : 0, options);
  comm.all_reduce(t, ReduceOp::kMax, "any_rank_flagged");
  return t.item<int>() != 0;
}

}  // namespace chimera::launch
