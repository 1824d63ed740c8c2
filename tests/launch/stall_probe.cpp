// Test-only program for the hang test (communicator_test.cpp, StalledRank):
//   stall_probe <timeout_s> <stalled_rank>
// Every rank does one all-reduce (#0), then `stalled_rank` sleeps far past the
// timeout before the second one (#1). The others' watchdogs must abort the job
// with a message naming the stalled rank and the collective.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <thread>

#include "launch/world.h"

int main(int argc, char** argv) {
  using namespace chimera::launch;
  const double timeout_s = argc > 1 ? std::atof(argv[1]) : 3;
  const int stalled = argc > 2 ? std::atoi(argv[2]) : 1;
  auto& world = World::init({/*use_cuda=*/false});
  CommunicatorOptions options;
  options.backend = "mpi";
  options.timeout_s = timeout_s;
  auto comm = world.new_communicator(options, torch::Device(torch::kCPU));
  auto t = torch::ones({4});
  comm->all_reduce(t);
  if (world.rank() == stalled) std::this_thread::sleep_for(std::chrono::seconds(60));
  comm->all_reduce(t);
  std::printf("rank %d: not stalled, finished\n", world.rank());
  return 0;
}
