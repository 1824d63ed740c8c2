#include <gtest/gtest.h>

#include <cstring>
#include <set>

#include "data/episode_simulator.h"
#include "data/scene.h"
#include "models/pose.h"

namespace chimera::data {
namespace {

EpisodeOptions small(int64_t length = 200) {
  EpisodeOptions o;
  o.length = length;
  o.alt_count = 24;
  o.camera.image_size = 28;
  return o;
}

TEST(Simulator, SameSeedSameEpisode) {
  const auto a = simulate_episode(42, small(64)), b = simulate_episode(42, small(64));
  EXPECT_EQ(a.rgb, b.rgb);
  EXPECT_EQ(a.pose, b.pose);
  EXPECT_EQ(a.alt_rgb, b.alt_rgb);
  EXPECT_EQ(a.alt_first_seen, b.alt_first_seen);
  EXPECT_NE(a.rgb, simulate_episode(43, small(64)).rgb);
}

TEST(Simulator, OdometryIntegratesToPoses) {
  const auto ep = simulate_episode(7, small());
  const int64_t T = ep.length;
  auto poses = torch::from_blob(const_cast<float*>(ep.pose.data()), {T, 7}, torch::kFloat32).to(torch::kFloat64);
  auto odom = torch::from_blob(const_cast<float*>(ep.odometry.data()), {T, 7}, torch::kFloat32).to(torch::kFloat64);
  auto integrated = models::integrate_odometry(poses[0], odom);
  EXPECT_LT((integrated - poses).slice(1, 0, 3).abs().max().item<double>(), 1e-3);
  EXPECT_LT(models::geodesic_deg(models::quat_to_matrix(integrated.slice(1, 3, 7)),
                                 models::quat_to_matrix(poses.slice(1, 3, 7)))
                .max()
                .item<double>(),
            0.05);
  // Every step is one action: a forward step of 0.10 m, a turn of 5°, or no motion (collision).
  for (int64_t t = 1; t < T; ++t) {
    const double d = odom[t].slice(0, 0, 3).norm().item<double>();
    const double turn = 2 * std::acos(std::min(1.0, std::abs(odom[t][3].item<double>()))) * 180 / M_PI;
    const bool forward = std::abs(d - 0.10) < 1e-4 && turn < 1e-2;
    const bool turned = d < 1e-4 && std::abs(turn - 5.0) < 1e-2;
    const bool stayed = d < 1e-4 && turn < 1e-2;
    EXPECT_TRUE(forward || turned || stayed) << "step " << t << ": " << d << " m, " << turn << " deg";
  }
}

TEST(Simulator, NoisyOdometryDiffersFromTruth) {
  auto o = small(64);
  o.odometry_noise = 0.01;
  const auto noisy = simulate_episode(7, o), clean = simulate_episode(7, small(64));
  EXPECT_EQ(noisy.pose, clean.pose);
  EXPECT_NE(noisy.odometry, clean.odometry);
}

TEST(Simulator, AgentStaysFreeAndVisitsSeveralRooms) {
  auto o = small(800);
  o.alt_count = 4;
  const auto ep = simulate_episode(9, o);
  const Scene scene(9);
  std::set<int> rooms;
  for (int64_t t = 0; t < ep.length; ++t) {
    const double x = ep.pose[t * 7], z = ep.pose[t * 7 + 2];
    EXPECT_TRUE(scene.is_free(x, z, 0.149)) << "step " << t;
    rooms.insert(scene.room_at(x, z));
  }
  EXPECT_GE(rooms.size(), 3u);
}

TEST(Simulator, AlternativeViewsAreNearNeverObservedAndFirstSeenIsRight) {
  const auto o = small();
  const auto ep = simulate_episode(21, o);
  const size_t frame = 28 * 28 * 3;
  for (int64_t a = 0; a < ep.num_alt(); ++a) {
    const float* q = &ep.alt_pose[a * 7];
    const int fs = ep.alt_first_seen[a];
    ASSERT_GE(fs, 0);
    ASSERT_LT(fs, ep.length);
    double min_d = 1e9;
    int64_t first_within = -1;
    for (int64_t t = 0; t < ep.length; ++t) {
      const double d = std::hypot(ep.pose[t * 7] - q[0], ep.pose[t * 7 + 2] - q[2]);
      min_d = std::min(min_d, d);
      if (first_within < 0 && d <= o.alt_radius_m) first_within = t;
      EXPECT_NE(std::memcmp(ep.alt_rgb.data() + a * frame, ep.rgb.data() + t * frame, frame), 0);
    }
    EXPECT_LE(min_d, o.alt_radius_m + 1e-4);
    EXPECT_GE(min_d, 0.05 - 1e-4);  // never an observed position, hence never an observed pose
    EXPECT_LE(first_within, fs);     // within the radius at first_seen (in sight, hence maybe later)
    const double d_fs = std::hypot(ep.pose[fs * 7] - q[0], ep.pose[fs * 7 + 2] - q[2]);
    EXPECT_LE(d_fs, o.alt_radius_m + 1e-4);
  }
}

}  // namespace
}  // namespace chimera::data
