#pragma once
// Scene seeds of the three splits, disjoint by construction (like RPE-train /
// RPE-val / RPE-test): split base 0 / 10^12 / 2·10^12, plus base_seed · 10^6, plus
// the episode index (< 10^6).
#include <cstdint>
#include <stdexcept>
#include <string>

namespace chimera::data {

constexpr int64_t kSplitStride = 1'000'000'000'000;  // between splits
constexpr int64_t kSeedStride = 1'000'000;           // between base seeds; max episodes per file

inline int64_t split_base(const std::string& split) {
  if (split == "train") return 0;
  if (split == "val") return kSplitStride;
  if (split == "test") return 2 * kSplitStride;
  throw std::invalid_argument("unknown split '" + split + "' (train|val|test)");
}

inline int64_t scene_seed(const std::string& split, int64_t base_seed, int64_t episode) {
  if (episode < 0 || episode >= kSeedStride) throw std::invalid_argument("episode index must be in [0, 10^6)");
  if (base_seed < 0 || base_seed >= kSplitStride / kSeedStride) throw std::invalid_argument("seed must be in [0, 10^6)");
  return split_base(split) + base_seed * kSeedStride + episode;
}

// The split a scene seed belongs to.
inline std::string split_of_seed(int64_t seed) {
  return seed < kSplitStride ? "train" : (seed < 2 * kSplitStride ? "val" : "test");
}

}  // namespace chimera::data
