#pragma once
// `chimera bench cache` (trainer/bench/bench_cache.cpp).
#include "trainer/bench/bench_report.h"

namespace chimera::bench {

// Distillation step time with the targets read from a cache (prefetched) vs
// computed by a live teacher vs none (λ = 0), and the cache builder's targets/s
// and teacher FLOP rate. Sizes come from the config (configs/tiny.yaml on a CPU,
// the paper configs on a GPU); inputs and weights are random.
void bench_cache(const BenchArgs& args, Report& report);

}  // namespace chimera::bench
