// `chimera bench simulate`: rendering rate of the built-in simulator.
#include "trainer/bench/bench_report.h"

#include <stdexcept>

namespace chimera::bench {

void bench_simulate(const BenchArgs&, Report&) {
  throw std::runtime_error("bench simulate: the simulator has not landed yet");
}

}  // namespace chimera::bench
