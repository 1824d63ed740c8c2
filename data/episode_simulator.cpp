#include "data/episode_simulator.h"

#include <cmath>
#include <cstring>
#include <stdexcept>
#include <string>
#include <unordered_map>

#include "data/odometry_error.h"
#include "data/renderer.h"
#include "data/scene.h"
#include "models/pose.h"

namespace chimera::data {
namespace {

uint64_t fnv1a(const uint8_t* p, size_t n) {
  uint64_t h = 1469598103934665603ull;
  for (size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 1099511628211ull;
  return h;
}

void write_pose(float* out, const Pose2& p, double height) {
  out[0] = static_cast<float>(p.x);
  out[1] = static_cast<float>(height);
  out[2] = static_cast<float>(p.z);
  out[3] = static_cast<float>(std::cos(0.5 * p.yaw));
  out[4] = 0.f;
  out[5] = static_cast<float>(std::sin(0.5 * p.yaw));
  out[6] = 0.f;
}

}  // namespace

Episode simulate_episode(int64_t scene_seed, const EpisodeOptions& o) {
  if (o.length < 1) throw std::invalid_argument("simulate_episode: length must be >= 1");
  const Scene scene(static_cast<uint64_t>(scene_seed));
  const Renderer renderer(o.camera);
  const size_t frame = renderer.frame_bytes();
  const double h = o.camera.camera_height;
  ExploringAgent agent(scene, o.motion, static_cast<uint64_t>(scene_seed));
  const auto traj = agent.run(o.length);
  const size_t T = traj.size();

  Episode ep;
  ep.scene_seed = scene_seed;
  ep.length = o.length;
  ep.image_size = o.camera.image_size;
  ep.rgb.resize(T * frame);
  ep.pose.resize(T * 7);
  std::unordered_multimap<uint64_t, size_t> seen_images;
  for (size_t t = 0; t < T; ++t) {
    renderer.render(scene, traj[t].x, traj[t].z, traj[t].yaw, ep.rgb.data() + t * frame);
    write_pose(ep.pose.data() + t * 7, traj[t], h);
    seen_images.emplace(fnv1a(ep.rgb.data() + t * frame, frame), t);
  }

  // Odometry from the poses (models/pose), in double, then optional noise.
  auto poses = torch::from_blob(ep.pose.data(), {static_cast<int64_t>(T), 7}, torch::kFloat32).to(torch::kFloat64);
  // Exact yaw-only quaternions in double (the float32 ones lose precision).
  {
    auto acc = poses.accessor<double, 2>();
    for (size_t t = 0; t < T; ++t) {
      acc[t][0] = traj[t].x, acc[t][1] = h, acc[t][2] = traj[t].z;
      acc[t][3] = std::cos(0.5 * traj[t].yaw), acc[t][5] = std::sin(0.5 * traj[t].yaw);
    }
  }
  auto odom = models::odometry_from_poses(poses).contiguous();
  apply_odometry_error(odom, o.odometry_error, mix_seed(static_cast<uint64_t>(scene_seed), 0x0D0E));
  if (o.odometry_noise > 0) {
    Rng noise(mix_seed(static_cast<uint64_t>(scene_seed), 0x0D0));
    auto acc = odom.accessor<double, 2>();
    for (size_t t = 1; t < T; ++t) {
      acc[t][0] += o.odometry_noise * noise.normal();
      acc[t][2] += o.odometry_noise * noise.normal();
      const double dyaw = o.odometry_noise * noise.normal();
      auto q = torch::tensor({acc[t][3], acc[t][4], acc[t][5], acc[t][6]}, torch::kFloat64);
      auto qn = models::quat_normalize(
          models::quat_multiply(q, models::yaw_to_quat(torch::tensor(dyaw, torch::kFloat64))));
      for (int k = 0; k < 4; ++k) acc[t][3 + k] = qn[k].item<double>();
    }
  }
  auto odom_f = odom.to(torch::kFloat32).contiguous();
  ep.odometry.assign(odom_f.data_ptr<float>(), odom_f.data_ptr<float>() + T * 7);

  // Alternative views.
  Rng rng(mix_seed(static_cast<uint64_t>(scene_seed), 0xA17));
  const double r = o.alt_radius_m, radius = o.motion.radius_m;
  const auto A = static_cast<size_t>(o.alt_count);
  ep.alt_rgb.resize(A * frame);
  ep.alt_pose.resize(A * 7);
  ep.alt_first_seen.resize(A);
  for (size_t k = 0; k < A; ++k) {
    bool placed = false;
    for (int attempt = 0; attempt < 2000 && !placed; ++attempt) {
      const auto& anchor = traj[static_cast<size_t>(rng.uniform_int(0, static_cast<int64_t>(T) - 1))];
      const double rho = r * std::sqrt(rng.uniform()), phi = rng.uniform(0, 2 * M_PI);
      const Pose2 p{anchor.x + rho * std::cos(phi), anchor.z + rho * std::sin(phi), rng.uniform(-M_PI, M_PI)};
      if (!scene.is_free(p.x, p.z, radius)) continue;
      if (!scene.segment_free(anchor.x, anchor.z, p.x, p.z, 0.0)) continue;
      bool far = true;
      for (const auto& q : traj)
        if (std::hypot(q.x - p.x, q.z - p.z) < 0.05) {
          far = false;
          break;
        }
      if (!far) continue;
      uint8_t* img = ep.alt_rgb.data() + k * frame;
      renderer.render(scene, p.x, p.z, p.yaw, img);
      bool duplicate = false;
      auto range = seen_images.equal_range(fnv1a(img, frame));
      for (auto it = range.first; it != range.second && !duplicate; ++it)
        duplicate = std::memcmp(img, ep.rgb.data() + it->second * frame, frame) == 0;
      if (duplicate) continue;
      int32_t first = -1;
      for (size_t t = 0; t < T && first < 0; ++t)
        if (std::hypot(traj[t].x - p.x, traj[t].z - p.z) <= r &&
            scene.segment_free(traj[t].x, traj[t].z, p.x, p.z, 0.0))
          first = static_cast<int32_t>(t);
      if (first < 0) continue;  // cannot happen: the anchor qualifies
      write_pose(ep.alt_pose.data() + k * 7, p, h);
      ep.alt_first_seen[k] = first;
      placed = true;
    }
    if (!placed)
      throw std::runtime_error("simulator: could not place alternative view " + std::to_string(k) + " in scene " +
                               std::to_string(scene_seed));
  }
  return ep;
}

}  // namespace chimera::data
