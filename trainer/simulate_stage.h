#pragma once
// `chimera simulate` as a function: data.* -> the simulator's options, then
// the split written to data.out (default: the path of data.<split>).
#include "data/simulator.h"
#include "trainer/config/config.h"

namespace chimera::trainer {

data::SimulateOptions simulate_options(const config::Config& config);

// Simulates the split (all cores), printing one line before and after.
data::SimulateResult run_simulation(const config::Config& config);

}  // namespace chimera::trainer
