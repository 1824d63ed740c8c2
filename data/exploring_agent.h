#pragma once
// An agent that explores a scene with the discrete actions {forward, turn left,
// turn right}. It repeatedly picks a goal in the least-visited room (ties broken
// at random), plans a grid path to it and follows it (turn towards a carrot
// 0.5 m ahead, else step forward); now and then it stops to look around (a burst
// of turns). Forward steps that would collide leave the agent where it is
// (collision-aware, like Habitat without sliding) and trigger a re-plan.
#include <cstdint>
#include <vector>

#include "data/grid_planner.h"
#include "data/scene.h"

namespace chimera::data {

struct MotionOptions {
  double forward_m = 0.10;  // train 0.10, test shift 0.25
  double turn_deg = 5.0;    // train 5, test shift 10
  double radius_m = 0.15;   // agent's collision radius
};

// Planar agent state; the camera is at (x, camera_height, z).
struct Pose2 {
  double x = 0, z = 0, yaw = 0;  // yaw about +y, forward = (−sin yaw, 0, −cos yaw)
};

enum class Action : int8_t { kNone = -1, kForward = 0, kTurnLeft = 1, kTurnRight = 2 };

class ExploringAgent {
 public:
  ExploringAgent(const Scene& scene, const MotionOptions& motion, uint64_t seed);

  // `steps` poses: pose 0 is the start (a random free place and heading), pose t the
  // result of action t. actions[0] = kNone.
  std::vector<Pose2> run(int64_t steps, std::vector<Action>* actions = nullptr);

 private:
  bool pick_goal();
  Action policy();
  void apply(Action a);

  const Scene& scene_;
  MotionOptions motion_;
  GridPlanner planner_;
  Rng rng_;
  Pose2 pose_;
  std::vector<int> room_visits_;
  std::vector<std::pair<int, int>> path_;
  size_t progress_ = 0;
  int look_around_ = 0, look_dir_ = 1, stuck_ = 0;
};

}  // namespace chimera::data
