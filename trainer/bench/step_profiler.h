#pragma once
// Where one benchmark step's time goes (`chimera bench ... --profile DIR`): the step runs once
// more, untimed, under the Kineto profiler (CPU ops + CUDA kernels, what torch.profiler records),
// its Chrome trace (chrome://tracing, Perfetto) is written to DIR, and the record gets a summary:
//   profile_trace          the trace file
//   profile_wall_ms        the profiled step, host wall time (device synchronised)
//   profile_gpu_busy_ms    union of the CUDA kernels' intervals; busy / wall well below 1 means
//   profile_gpu_busy_fraction  the GPU waits on the host (launch-bound) or on data
//   profile_kernels        CUDA kernels launched
//   profile_top            the 12 kernels (CPU: ops, inclusive time) with the most time:
//                          "ms calls name; ..." (a name over 80 characters keeps its
//                          first 77 and ends in "...": one entry for all that share them)
#include <functional>
#include <string>

#include <c10/core/Device.h>

#include "trainer/bench/bench_report.h"

namespace chimera::bench {

// Runs fn once under the profiler and sets the fields above on `record`. `name` (e.g.
// "teacher-train-b32-T400") names the trace file DIR/<name>.json.
void profile_step(const std::string& dir, const std::string& name, const c10::Device& device,
                  const std::function<void()>& fn, Record& record);

}  // namespace chimera::bench
