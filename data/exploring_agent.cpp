#include "data/exploring_agent.h"

#include <cmath>
#include <stdexcept>
#include <string>

namespace chimera::data {
namespace {

double wrap_angle(double a) {
  while (a > M_PI) a -= 2 * M_PI;
  while (a < -M_PI) a += 2 * M_PI;
  return a;
}
double cell_center(int i) { return (i + 0.5) * Scene::kCell; }

}  // namespace

ExploringAgent::ExploringAgent(const Scene& scene, const MotionOptions& motion, uint64_t seed)
    : scene_(scene),
      motion_(motion),
      planner_(scene, motion.radius_m + 0.05),
      rng_(mix_seed(seed, 0xA6E47)),
      room_visits_(scene.num_rooms(), 0) {
  // Start in a random navigable cell of a random room, random heading.
  for (int attempt = 0; attempt < 64; ++attempt) {
    const int room = static_cast<int>(rng_.uniform_int(0, scene.num_rooms() - 1));
    auto cells = planner_.room_cells(room);
    if (cells.empty()) continue;
    const auto c = cells[rng_.uniform_int(0, static_cast<int64_t>(cells.size()) - 1)];
    pose_ = {cell_center(c.first), cell_center(c.second), rng_.uniform(-M_PI, M_PI)};
    return;
  }
  throw std::runtime_error("simulator: scene " + std::to_string(scene.seed()) + " has no navigable cell");
}

bool ExploringAgent::pick_goal() {
  const int here = scene_.room_at(pose_.x, pose_.z);
  // Least-visited room other than the current one (random tie-break).
  int best = -1;
  double best_score = 1e30;
  for (int r = 0; r < scene_.num_rooms(); ++r) {
    const double score = room_visits_[r] + (r == here ? 1e6 : 0) + rng_.uniform();
    if (score < best_score) best_score = score, best = r;
  }
  const std::pair<int, int> from{static_cast<int>(pose_.x / Scene::kCell), static_cast<int>(pose_.z / Scene::kCell)};
  for (int attempt = 0; attempt < 8; ++attempt) {
    const int room = attempt < 4 ? best : static_cast<int>(rng_.uniform_int(0, scene_.num_rooms() - 1));
    auto cells = planner_.room_cells(room);
    if (cells.empty()) continue;
    auto goal = cells[rng_.uniform_int(0, static_cast<int64_t>(cells.size()) - 1)];
    auto p = planner_.path(from, goal);
    if (p.size() >= 2) {
      path_ = std::move(p);
      progress_ = 0;
      return true;
    }
  }
  path_.clear();
  return false;
}

Action ExploringAgent::policy() {
  if (look_around_ > 0) {
    --look_around_;
    return look_dir_ > 0 ? Action::kTurnLeft : Action::kTurnRight;
  }
  if (rng_.bernoulli(0.01)) {  // look around: a burst of 20–70 turns
    look_around_ = static_cast<int>(rng_.uniform_int(20, 70));
    look_dir_ = rng_.bernoulli(0.5) ? 1 : -1;
    return look_dir_ > 0 ? Action::kTurnLeft : Action::kTurnRight;
  }
  if (stuck_ > 0 || path_.empty() || progress_ + 1 >= path_.size()) {
    stuck_ = 0;
    if (!pick_goal()) return rng_.bernoulli(0.5) ? Action::kTurnLeft : Action::kTurnRight;
  }
  // Advance the carrot: the first path cell more than 0.5 m away, past the closest one.
  while (progress_ + 1 < path_.size()) {
    const auto& c = path_[progress_];
    if (std::hypot(cell_center(c.first) - pose_.x, cell_center(c.second) - pose_.z) > 0.5) break;
    ++progress_;
  }
  const auto& target = path_[progress_];
  const double tx = cell_center(target.first) - pose_.x, tz = cell_center(target.second) - pose_.z;
  if (progress_ + 1 >= path_.size() && std::hypot(tx, tz) < 0.3) {  // reached the goal
    path_.clear();
    return rng_.bernoulli(0.5) ? Action::kTurnLeft : Action::kTurnRight;
  }
  const double want = std::atan2(-tx, -tz);
  const double err = wrap_angle(want - pose_.yaw);
  const double turn = motion_.turn_deg * M_PI / 180.0;
  if (std::abs(err) > std::max(0.6 * turn, 10.0 * M_PI / 180.0)) return err > 0 ? Action::kTurnLeft : Action::kTurnRight;
  return Action::kForward;
}

void ExploringAgent::apply(Action a) {
  const double turn = motion_.turn_deg * M_PI / 180.0;
  if (a == Action::kTurnLeft) {
    pose_.yaw = wrap_angle(pose_.yaw + turn);
  } else if (a == Action::kTurnRight) {
    pose_.yaw = wrap_angle(pose_.yaw - turn);
  } else if (a == Action::kForward) {
    const double nx = pose_.x - std::sin(pose_.yaw) * motion_.forward_m;
    const double nz = pose_.z - std::cos(pose_.yaw) * motion_.forward_m;
    if (scene_.segment_free(pose_.x, pose_.z, nx, nz, motion_.radius_m)) {
      pose_.x = nx;
      pose_.z = nz;
    } else {
      stuck_ = 1;
    }
  }
}

std::vector<Pose2> ExploringAgent::run(int64_t steps, std::vector<Action>* actions) {
  std::vector<Pose2> poses;
  poses.reserve(static_cast<size_t>(steps));
  if (actions) actions->assign(1, Action::kNone);
  for (int64_t t = 0; t < steps; ++t) {
    if (t > 0) {
      const Action a = policy();
      apply(a);
      if (actions) actions->push_back(a);
    }
    const int room = scene_.room_at(pose_.x, pose_.z);
    if (room >= 0) ++room_visits_[room];
    poses.push_back(pose_);
  }
  return poses;
}

}  // namespace chimera::data
