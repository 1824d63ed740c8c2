#pragma once
// Graceful stop on preemption: SIGTERM (scancel, the scheduler's preemption,
// mpirun forwarding) and SIGUSR1 (SLURM `--signal=USR1@<s>`) only set a flag;
// the training loop polls it, agrees on it across ranks with any_rank_flagged()
// (ranks get the signal at different steps), checkpoints and exits. A second
// SIGTERM kills at once (the handler resets to the default after the first).
#include "launch/communicator.h"

namespace chimera::launch {

// Idempotent; installs the SIGTERM and SIGUSR1 handlers.
void install_stop_handlers();
// True once a handled signal arrived (or request_stop was called).
bool stop_requested();
// The signal number that set the flag, 0 if none.
int stop_signal();
// Sets the flag as a signal would (tests, or a loop that wants to stop itself).
void request_stop(int signal_number);
void clear_stop_request();

// Collective (every rank calls it at the same step): true on every rank when
// `flag` is true on any rank. One all-reduce (MAX) of one int.
bool any_rank_flagged(Communicator& comm, bool flag);

}  // namespace chimera::launch
