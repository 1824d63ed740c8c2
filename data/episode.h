#pragma once
// One simulated Mem-RPE episode in memory, laid out exactly as its rows in the
// HDF5 file (data/SCHEMA.md). S = image side, T = length, A = alternative views.
#include <cstdint>
#include <vector>

namespace chimera::data {

struct Episode {
  int64_t scene_seed = 0;
  int64_t length = 0;      // T
  int64_t image_size = 0;  // S
  std::vector<uint8_t> rgb;             // (T, S, S, 3) observed frames, HWC
  std::vector<float> pose;              // (T, 7) absolute camera pose (t xyz, q wxyz), world frame
  std::vector<float> odometry;          // (T, 7) pose of step t in the frame of step t−1 (u_0 = identity)
  std::vector<uint8_t> alt_rgb;         // (A, S, S, 3) alternative (never observed) views
  std::vector<float> alt_pose;          // (A, 7) their absolute poses
  std::vector<int32_t> alt_first_seen;  // (A) first step whose position is within the radius, in sight
  int64_t num_alt() const { return static_cast<int64_t>(alt_first_seen.size()); }
};

}  // namespace chimera::data
