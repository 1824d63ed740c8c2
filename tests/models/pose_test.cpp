// Pose math against hand-computed cases (y up, −z forward; positive yaw = turn left).
#include <gtest/gtest.h>

#include <cmath>

#include "models/pose.h"

namespace chimera::models {
namespace {

const auto kF64 = torch::TensorOptions().dtype(torch::kFloat64);

torch::Tensor pose(double tx, double ty, double tz, double yaw_deg) {
  auto q = yaw_to_quat(torch::tensor(yaw_deg * M_PI / 180.0, kF64));
  return torch::cat({torch::tensor({tx, ty, tz}, kF64), q});
}

void expect_close(const torch::Tensor& a, const torch::Tensor& b, double tol = 1e-9) {
  ASSERT_EQ(a.sizes(), b.sizes());
  EXPECT_TRUE(torch::allclose(a, b, 0, tol)) << "got\n" << a << "\nexpected\n" << b;
}

TEST(Pose, IdentityQuaternionIsIdentityMatrix) {
  expect_close(quat_to_matrix(torch::tensor({1.0, 0.0, 0.0, 0.0}, kF64)), torch::eye(3, kF64));
  auto I = identity_pose({2, 3});
  EXPECT_EQ(I.sizes(), (std::vector<int64_t>{2, 3, 7}));
  expect_close(pose_to_matrix(I), torch::eye(4, kF64).expand({2, 3, 4, 4}));
}

TEST(Pose, NinetyDegreeLeftTurnAboutY) {
  // Yaw +90°: forward (0,0,−1) becomes (−1,0,0) (the agent now faces −x, i.e. it turned left).
  auto R = quat_to_matrix(yaw_to_quat(torch::tensor(M_PI / 2, kF64)));
  auto expected = torch::tensor({0.0, 0.0, 1.0, 0.0, 1.0, 0.0, -1.0, 0.0, 0.0}, kF64).reshape({3, 3});
  expect_close(R, expected);
  auto fwd = torch::matmul(R, torch::tensor({0.0, 0.0, -1.0}, kF64));
  expect_close(fwd, torch::tensor({-1.0, 0.0, 0.0}, kF64));
}

TEST(Pose, QuaternionMatrixRoundTrip) {
  torch::manual_seed(0);
  auto q = quat_normalize(torch::randn({64, 4}, kF64));
  q = torch::where(q.index({torch::indexing::Slice(), torch::indexing::Slice(0, 1)}) < 0, -q, q);
  expect_close(matrix_to_quat(quat_to_matrix(q)), q, 1e-9);
  // 180° rotations (w = 0) take the other branches of Shepperd's method.
  auto half_turns = torch::tensor({0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0}, kF64).reshape({3, 4});
  auto back = matrix_to_quat(quat_to_matrix(half_turns));
  expect_close(quat_to_matrix(back), quat_to_matrix(half_turns));
}

TEST(Pose, ComposeTwoNinetyDegreeTurnsAndSteps) {
  // Walk 1 m forward, turn left 90°, walk 1 m forward: end at (−1, 0, −1) facing −x.
  auto step = pose(0, 0, -1, 0);
  auto turn = pose(0, 0, 0, 90);
  auto p = pose_compose(pose_compose(step, turn), step);
  expect_close(p, pose(-1, 0, -1, 90));
  auto two_turns = pose_compose(turn, turn);
  expect_close(quat_to_matrix(two_turns.slice(0, 3, 7)),
               torch::diag(torch::tensor({-1.0, 1.0, -1.0}, kF64)));
}

TEST(Pose, InverseComposeIsIdentity) {
  torch::manual_seed(1);
  auto p = torch::cat({torch::randn({10, 3}, kF64), quat_normalize(torch::randn({10, 4}, kF64))}, -1);
  expect_close(pose_compose(pose_inverse(p), p), identity_pose({10}), 1e-9);
  expect_close(pose_compose(p, pose_inverse(p)), identity_pose({10}), 1e-9);
  expect_close(pose_to_matrix(pose_inverse(p)), torch::linalg_inv(pose_to_matrix(p)), 1e-9);
  expect_close(pose_to_matrix(pose_compose(p, p)), torch::matmul(pose_to_matrix(p), pose_to_matrix(p)), 1e-9);
}

TEST(Pose, RelativePoseInAgentFrame) {
  // Agent at (2, 0, 0) facing −x (yaw 90°). A query 1 m in front of it, facing the same way,
  // is at (1, 0, 0) in the world and at (0, 0, −1) in the agent's frame, identity rotation.
  auto agent = pose(2, 0, 0, 90).unsqueeze(0);
  auto queries = torch::stack({pose(1, 0, 0, 90), pose(2, 0, 0, 0), pose(2, 0, -1, 90)});
  auto rel = relative_pose(agent, queries);
  expect_close(rel.translation,
               torch::tensor({0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0}, kF64).reshape({3, 3}));
  expect_close(rel.rotation[0], torch::eye(3, kF64));
  // Query facing −z (yaw 0) seen from an agent at yaw 90°: rotated by −90° in the agent's frame.
  expect_close(rel.rotation[1], quat_to_matrix(yaw_to_quat(torch::tensor(-M_PI / 2, kF64))));
}

TEST(Pose, OdometryIntegratesBackToPoses) {
  torch::manual_seed(2);
  auto yaw = torch::cumsum(torch::randn({2, 20}, kF64) * 0.3, -1);
  auto xyz = torch::cumsum(torch::randn({2, 20, 3}, kF64) * 0.1, 1);
  auto poses = torch::cat({xyz, yaw_to_quat(yaw)}, -1);  // (2, 20, 7)
  auto u = odometry_from_poses(poses);
  expect_close(u.select(1, 0), identity_pose({2}), 1e-12);
  expect_close(integrate_odometry(poses.select(1, 0), u), poses, 1e-9);
  // Any rotations (not only yaw) and a length that is no power of two: the scan equals composing
  // the steps one after another.
  auto q = quat_normalize(torch::randn({3, 37, 4}, kF64));
  auto steps = torch::cat({torch::randn({3, 37, 3}, kF64) * 0.2, q}, -1);
  auto start = torch::cat({torch::randn({3, 3}, kF64), quat_normalize(torch::randn({3, 4}, kF64))}, -1);
  std::vector<torch::Tensor> sequential;
  auto current = start;
  for (int64_t t = 0; t < 37; ++t) sequential.push_back(current = pose_compose(current, steps.select(1, t)));
  expect_close(integrate_odometry(start, steps), torch::stack(sequential, 1), 1e-9);
  // Hand case: a pure forward step of 0.1 m in the previous frame.
  auto p = torch::stack({pose(0, 0, 0, 90), pose(-0.1, 0, 0, 90)});
  expect_close(odometry_from_poses(p)[1], pose(0, 0, -0.1, 0), 1e-12);
}

TEST(Pose, SvdProjectionOfNoisyRotation) {
  torch::manual_seed(3);
  auto R = quat_to_matrix(quat_normalize(torch::randn({8, 4}, kF64)));
  auto noisy = R + 0.01 * torch::randn({8, 3, 3}, kF64);
  auto P = project_to_so3(noisy);
  expect_close(torch::matmul(P.transpose(-1, -2), P), torch::eye(3, kF64).expand({8, 3, 3}), 1e-9);
  expect_close(torch::linalg_det(P), torch::ones({8}, kF64), 1e-9);
  EXPECT_LT(geodesic_deg(P, R).max().item<double>(), 2.0);
  // A reflection is mapped to a proper rotation (det +1), an exact rotation to itself.
  auto reflection = torch::diag(torch::tensor({1.0, 1.0, -1.0}, kF64));
  expect_close(torch::linalg_det(project_to_so3(reflection)), torch::tensor(1.0, kF64));
  expect_close(project_to_so3(R), R, 1e-9);
}

TEST(Pose, KnownThirtyDegreeRotationGivesThirtyDegrees) {
  auto R30 = quat_to_matrix(yaw_to_quat(torch::tensor(M_PI / 6, kF64)));
  EXPECT_NEAR(geodesic_deg(torch::eye(3, kF64), R30).item<double>(), 30.0, 1e-6);
  EXPECT_NEAR(rotation_error_deg(2.0 * R30, torch::eye(3, kF64)).item<double>(), 30.0, 1e-6);
  // About another axis too: 30° about x.
  auto qx = torch::tensor({std::cos(M_PI / 12), std::sin(M_PI / 12), 0.0, 0.0}, kF64);
  EXPECT_NEAR(geodesic_deg(quat_to_matrix(qx), torch::eye(3, kF64)).item<double>(), 30.0, 1e-6);
  EXPECT_NEAR(geodesic_deg(torch::eye(3, kF64), torch::eye(3, kF64)).item<double>(), 0.0, 1e-6);
}

TEST(Pose, TranslationErrorAndSplit) {
  auto e = translation_error(torch::tensor({{3.0, 4.0, 0.0}}, kF64), torch::zeros({1, 3}, kF64));
  expect_close(e, torch::tensor({5.0}, kF64));
  auto p12 = torch::arange(24, kF64).reshape({2, 12});
  auto s = split_pose12(p12);
  EXPECT_EQ(s.translation.sizes(), (std::vector<int64_t>{2, 3}));
  EXPECT_EQ(s.rotation.sizes(), (std::vector<int64_t>{2, 3, 3}));
  EXPECT_EQ(s.rotation[1][0][1].item<double>(), 16.0);
}

TEST(Pose, FloatInputsStayFloat) {
  auto p = identity_pose({4}, torch::kFloat32);
  EXPECT_EQ(pose_compose(p, p).dtype(), torch::kFloat32);
  EXPECT_EQ(quat_to_matrix(p.slice(1, 3, 7)).dtype(), torch::kFloat32);
}

}  // namespace
}  // namespace chimera::models
