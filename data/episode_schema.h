#pragma once
// Names and version of the HDF5 episode schema (data/SCHEMA.md). Shared by the
// writer and the reader so the two cannot drift.
#include <cstdint>

namespace chimera::data::schema {

constexpr int64_t kVersion = 1;
constexpr const char* kSimulator = "chimera-sim 1.0";

constexpr const char* kFramesRgb = "frames/rgb";             // uint8  [N, T, S, S, 3]
constexpr const char* kFramesPose = "frames/pose";           // float32 [N, T, 7]
constexpr const char* kFramesOdometry = "frames/odometry";   // float32 [N, T, 7]
constexpr const char* kAltRgb = "alt/rgb";                   // uint8  [N, A, S, S, 3]
constexpr const char* kAltPose = "alt/pose";                 // float32 [N, A, 7]
constexpr const char* kAltFirstSeen = "alt/first_seen";      // int32  [N, A]
constexpr const char* kEpisodeLength = "episodes/length";    // int32  [N]
constexpr const char* kEpisodeSceneSeed = "episodes/scene_seed";  // int64 [N]

}  // namespace chimera::data::schema
