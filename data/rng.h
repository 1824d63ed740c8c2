#pragma once
// A small, portable, deterministic random generator (splitmix64 seeding +
// xoshiro256**). std:: distributions are implementation-defined, so every random
// draw in data/ goes through this class: the same seed gives the same episodes
// and the same sampler order on every platform and compiler.
#include <cstdint>

namespace chimera::data {

// Mixes any number of 64-bit values into one well-spread seed.
uint64_t mix_seed(uint64_t a, uint64_t b = 0, uint64_t c = 0, uint64_t d = 0);

class Rng {
 public:
  explicit Rng(uint64_t seed);
  uint64_t next_u64();
  double uniform();                         // [0, 1)
  double uniform(double lo, double hi);     // [lo, hi)
  int64_t uniform_int(int64_t lo, int64_t hi);  // inclusive [lo, hi]
  double normal();                          // N(0, 1), Box–Muller
  bool bernoulli(double p) { return uniform() < p; }

 private:
  uint64_t s_[4];
};

}  // namespace chimera::data
