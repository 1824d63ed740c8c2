#include "data/odometry_error.h"

#include <cmath>
#include <stdexcept>

#include "data/rng.h"

namespace chimera::data {

void apply_odometry_error(torch::Tensor& odometry, const OdometryErrorOptions& o, uint64_t seed) {
  if (odometry.dim() != 2 || odometry.size(1) != 7 || odometry.scalar_type() != torch::kFloat64)
    throw std::invalid_argument("apply_odometry_error: odometry must be (T, 7) float64");
  if (!o.enabled()) return;
  Rng rng(seed);
  const double k_d = 1.0 + o.scale_std * rng.normal();
  const double k_theta = 1.0 + o.turn_scale_std * rng.normal();
  const double drift = o.yaw_drift_std * rng.normal();
  auto u = odometry.accessor<double, 2>();
  for (int64_t t = 1; t < odometry.size(0); ++t) {
    // The simulator's rotations are about +y only: q = (cos θ/2, 0, sin θ/2, 0).
    const double dx = u[t][0], dz = u[t][2];
    const double dtheta = 2.0 * std::atan2(u[t][5], u[t][3]);
    const double d = std::hypot(dx, dz), turn = std::abs(dtheta);
    if (d == 0.0 && turn == 0.0) continue;
    const double rot_sigma = o.rot_per_rad * turn + o.rot_per_m * d;
    const double trans_sigma = o.trans_per_m * d + o.trans_per_rad * turn;
    const double theta = k_theta * dtheta + drift * d + rot_sigma * rng.normal();
    u[t][0] = k_d * dx + trans_sigma * rng.normal();
    u[t][2] = k_d * dz + trans_sigma * rng.normal();
    u[t][3] = std::cos(0.5 * theta);
    u[t][4] = 0.0;
    u[t][5] = std::sin(0.5 * theta);
    u[t][6] = 0.0;
  }
}

}  // namespace chimera::data
