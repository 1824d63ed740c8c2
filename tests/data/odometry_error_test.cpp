// The odometry-error model (data/odometry_error.h): exact when off, systematic errors the same
// over a whole episode, per-step noise that grows with the distance driven and the angle turned.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>

#include "data/episode_simulator.h"
#include "data/odometry_error.h"

namespace chimera::data {
namespace {

// Exact odometry of T steps cycling forward 0.1 m, turn +5 deg, no motion (blocked), turn -5 deg.
torch::Tensor exact_odometry(int64_t T) {
  auto u = torch::zeros({T, 7}, torch::kFloat64);
  u.select(1, 3).fill_(1.0);
  const double half = 0.5 * 5.0 * M_PI / 180.0;
  for (int64_t t = 1; t < T; ++t) {
    switch (t % 4) {
      case 1: u[t][2] = -0.1; break;
      case 2: u[t][3] = std::cos(half), u[t][5] = std::sin(half); break;
      case 3: break;
      default: u[t][3] = std::cos(half), u[t][5] = -std::sin(half);
    }
  }
  return u;
}

double yaw(const torch::Tensor& u, int64_t t) { return 2.0 * std::atan2(u[t][5].item<double>(), u[t][3].item<double>()); }

TEST(OdometryError, OffLeavesTheOdometryExact) {
  const auto exact = exact_odometry(40);
  auto u = exact.clone();
  apply_odometry_error(u, OdometryErrorOptions{}, 1);
  EXPECT_TRUE(u.equal(exact));
}

TEST(OdometryError, ScaleErrorIsOneFactorForTheWholeEpisode) {
  const auto exact = exact_odometry(41);
  auto u = exact.clone();
  OdometryErrorOptions o;
  o.scale_std = 0.05;
  apply_odometry_error(u, o, 3);
  const double k = u[1][2].item<double>() / -0.1;
  EXPECT_NE(k, 1.0);
  for (int64_t t = 1; t < 41; ++t) {
    EXPECT_NEAR(u[t][2].item<double>(), k * exact[t][2].item<double>(), 1e-12) << t;
    EXPECT_NEAR(yaw(u, t), yaw(exact, t), 1e-12) << t;  // turns untouched
  }
  EXPECT_TRUE(u[0].equal(exact[0]));  // u_0 stays the identity
  EXPECT_TRUE(u[3].equal(exact[3]));  // a blocked step reports no motion
}

TEST(OdometryError, HeadingDriftGrowsWithTheDistanceDriven) {
  const auto exact = exact_odometry(41);
  auto u = exact.clone();
  OdometryErrorOptions o;
  o.yaw_drift_std = 0.05;
  apply_odometry_error(u, o, 5);
  // Forward steps of 0.1 m turn by b * 0.1; turns and blocked steps keep their exact angle.
  const double b = yaw(u, 1) / 0.1;
  EXPECT_NE(b, 0.0);
  for (int64_t t = 1; t < 41; ++t) {
    const double expected = yaw(exact, t) + (t % 4 == 1 ? b * 0.1 : 0.0);
    EXPECT_NEAR(yaw(u, t), expected, 1e-12) << t;
  }
}

TEST(OdometryError, StepNoiseIsProportionalToMotion) {
  // 4000 steps: the spread of the per-step errors is trans_per_m * 0.1 m on forward steps and
  // rot_per_rad * 5 deg on turns (within 10 %); a turn gets no translation error (trans_per_rad 0).
  const int64_t T = 4001;
  const auto exact = exact_odometry(T);
  auto u = exact.clone();
  OdometryErrorOptions o;
  o.trans_per_m = 0.2;
  o.rot_per_rad = 0.1;
  apply_odometry_error(u, o, 7);
  std::vector<double> dz, dtheta;
  for (int64_t t = 1; t < T; ++t) {
    if (t % 4 == 1) dz.push_back(u[t][2].item<double>() - exact[t][2].item<double>());
    if (t % 4 == 2) dtheta.push_back(yaw(u, t) - yaw(exact, t));
    if (t % 4 == 2) EXPECT_EQ(u[t][0].item<double>(), 0.0);
    if (t % 4 == 3) EXPECT_TRUE(u[t].equal(exact[t]));
  }
  auto spread = [](const std::vector<double>& v) { return torch::tensor(v).std().item<double>(); };
  EXPECT_NEAR(spread(dz), 0.2 * 0.1, 0.1 * 0.2 * 0.1);
  EXPECT_NEAR(spread(dtheta), 0.1 * 5.0 * M_PI / 180.0, 0.1 * 0.1 * 5.0 * M_PI / 180.0);
}

TEST(OdometryError, SimulatorAppliesItToOdometryOnlyAndDeterministically) {
  EpisodeOptions o;
  o.length = 64;
  o.alt_count = 2;
  o.camera.image_size = 28;
  const auto clean = simulate_episode(11, o);
  o.odometry_error.scale_std = 0.02;
  o.odometry_error.trans_per_m = 0.05;
  const auto noisy = simulate_episode(11, o), again = simulate_episode(11, o);
  EXPECT_EQ(noisy.pose, clean.pose);
  EXPECT_EQ(noisy.rgb, clean.rgb);
  EXPECT_NE(noisy.odometry, clean.odometry);
  EXPECT_EQ(noisy.odometry, again.odometry);
}

}  // namespace
}  // namespace chimera::data
