#pragma once
// Graceful stop on preemption: SIGUSR1 (SLURM `--signal=B:USR1@<s>` forwarded by
// the batch script, `scancel --signal=USR1`, mpirun forwarding) and SIGTERM
// (scancel, the scheduler's preemption or time limit) only set a flag; the
// training loop polls it, agrees on it across ranks with any_rank_flagged()
// (ranks get the signal at different steps), checkpoints and exits 75.
//
// When the handlers are in place (the race the SLURM tests hit under load):
//   - SIGUSR1 is caught from the moment the program is loaded (a static
//     initializer of this file, before main(), MPI_Init, reading the config,
//     the data or building the model), so a preemption signal that arrives
//     while Chimera is still starting is kept as a pending request and honoured
//     at the first step boundary instead of killing the process (SIGUSR1's
//     default action). Commands without a training loop never look at the
//     flag, so for them SIGUSR1 is ignored. launch/rank.sh ignores SIGUSR1
//     across the exec, which covers the dynamic loading before this file's
//     initializer; a signal lost in that window is sent again by the sbatch
//     script (launch/slurm/common.sh repeats it while the step runs).
//   - SIGTERM is caught once a training session exists (install_stop_handlers());
//     before that there is nothing to save and it ends the process as usual.
//
// Repeated signals (what users of srun/scancel/torchrun-style launchers get:
// `scancel` makes slurmstepd signal every task *and* srun forward its own
// SIGTERM, so one cancel often means two SIGTERMs):
//   - a repeated SIGUSR1, and the second SIGTERM, change nothing: one line on
//     stderr says the stop is already under way (the checkpoint is being written);
//   - the third SIGTERM ends the process at once (default action), for a user who
//     really wants it gone; so does SIGKILL (what SLURM sends KillWait seconds
//     after its SIGTERM) and SIGINT (Ctrl-C; not handled).
#include "launch/communicator.h"

namespace chimera::launch {

// The SIGTERM that forces the process down (the earlier ones only stop it gracefully).
inline constexpr int kForcedSigtermCount = 3;

// Idempotent; installs the SIGTERM and SIGUSR1 handlers. Keeps a stop request
// that arrived earlier (a SIGUSR1 during start-up), and the SIGTERM count.
void install_stop_handlers();
// True once a handled signal arrived (or request_stop was called).
bool stop_requested();
// The signal number that first set the flag, 0 if none.
int stop_signal();
// How many SIGTERMs were caught so far.
int sigterm_count();
// Sets the flag as a signal would (tests, or a loop that wants to stop itself).
void request_stop(int signal_number);
// Clears the flag and the SIGTERM count (tests).
void clear_stop_request();

// Collective (every rank calls it at the same step): true on every rank when
// `flag` is true on any rank. One all-reduce (MAX) of one int.
bool any_rank_flagged(Communicator& comm, bool flag);

}  // namespace chimera::launch
