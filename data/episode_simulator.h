#pragma once
// Simulates one episode from a scene seed: scene, exploring agent, rendering,
// odometry (optionally with the errors of an odometry estimate) and alternative query views.
//
// Alternative views: an anchor step t is drawn uniformly; the view is placed
// uniformly in the disc of radius alt_radius_m around the agent's position at t,
// where the agent fits and the straight line from the anchor is free (so the
// place is in sight of the trajectory), at least 5 cm from every observed
// position (so it never equals an observed pose), with a uniform random yaw; its
// image must differ from every observed image (checked byte-wise). first_seen is
// the first step whose position is within the radius with a free line of sight.
#include <cstdint>

#include "data/camera.h"
#include "data/episode.h"
#include "data/exploring_agent.h"
#include "data/odometry_error_options.h"

namespace chimera::data {

struct EpisodeOptions {
  int64_t length = 800;
  int64_t alt_count = 200;
  double alt_radius_m = 1.0;
  double odometry_noise = 0.0;  // std of N(0, σ²) added to odometry x, z (m) and yaw (rad), t ≥ 1
  OdometryErrorOptions odometry_error;  // drift that grows with distance and turn, before the white noise
  MotionOptions motion;
  Camera camera;
};

// Deterministic: the same (scene_seed, options) give the same episode bytes.
Episode simulate_episode(int64_t scene_seed, const EpisodeOptions& options);

}  // namespace chimera::data
