#pragma once
// Odometry-error model: turns the exact per-step motion into the estimate a wheel-odometry
// sensor would report. Errors grow with the distance travelled and the angle turned, as in
// the odometry motion model of Thrun, Burgard & Fox, "Probabilistic Robotics" (§5.4), plus
// per-episode systematic errors (a mis-calibrated wheel radius and wheel base), so the
// integrated pose drifts without bound instead of averaging out.
//
// For step t with exact planar increment (dx, dz) in the frame of step t−1 and turn dθ
// (d = |(dx, dz)|), per episode
//   k_d ~ N(1, scale_std²), k_θ ~ N(1, turn_scale_std²), b ~ N(0, yaw_drift_std²) (rad/m)
// and per step
//   dθ' = k_θ dθ + b d + N(0, (rot_per_rad |dθ| + rot_per_m d)²)
//   (dx', dz') = k_d (dx, dz) + N(0, (trans_per_m d + trans_per_rad |dθ|)²) per component
// A step without motion (a blocked forward) gets no error. u_0 stays the identity.
#include <cstdint>

#include <torch/types.h>

#include "data/odometry_error_options.h"

namespace chimera::data {

// odometry (T, 7) float64, yaw-only (the simulator's): modified in place, deterministic in seed.
void apply_odometry_error(torch::Tensor& odometry, const OdometryErrorOptions& options, uint64_t seed);

}  // namespace chimera::data
