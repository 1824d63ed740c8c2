#pragma once
// Pose math for Mem-RPE (DESIGN.md §4–5): SE(3) poses, quaternions, odometry,
// relative poses, SO(3) projection and the pose-error metrics.
//
// Conventions
//   * Frames: y up, −z forward, x right (Habitat). A yaw θ is a rotation about +y;
//     positive θ turns the agent LEFT (counter-clockwise seen from above). The
//     forward direction at yaw θ is (−sin θ, 0, −cos θ).
//   * A pose is a 7-vector (tx, ty, tz, qw, qx, qy, qz): translation + unit
//     quaternion (w, x, y, z). "Pose of B in frame A" maps B-frame coordinates to
//     A-frame coordinates: x_A = R x_B + t. An absolute pose is the pose in the world.
//   * Rotation matrices are (..., 3, 3), acting on column vectors.
//   * Every function is batched over any leading dimensions (written `...`), keeps the
//     input dtype/device, and is differentiable unless noted. Inputs of several tensors
//     must have broadcast-compatible leading dimensions where stated, else equal ones.
//   * Quaternions returned by the library have w >= 0 (q and −q are the same rotation).
#include <torch/torch.h>

namespace chimera::models {

// ---- quaternions ------------------------------------------------------------------
// q / |q|.                                                  (..., 4) -> (..., 4)
torch::Tensor quat_normalize(const torch::Tensor& q);
// Hamilton product a ⊗ b (rotation b first, then a).        (..., 4), (..., 4) -> (..., 4)
torch::Tensor quat_multiply(const torch::Tensor& a, const torch::Tensor& b);
// Unit quaternion (normalized first) -> rotation matrix.    (..., 4) -> (..., 3, 3)
torch::Tensor quat_to_matrix(const torch::Tensor& q);
// Rotation matrix -> unit quaternion with w >= 0 (Shepperd's method, numerically
// stable for every angle; not differentiable through the branch).  (..., 3, 3) -> (..., 4)
torch::Tensor matrix_to_quat(const torch::Tensor& R);
// Rotation about +y by `yaw` radians (positive = turn left).  (...) -> (..., 4)
torch::Tensor yaw_to_quat(const torch::Tensor& yaw);

// ---- SE(3) poses as 7-vectors -----------------------------------------------------
// Identity pose(s) of the given leading shape.               -> (*shape, 7)
torch::Tensor identity_pose(at::IntArrayRef shape, const torch::TensorOptions& options = torch::kFloat64);
// (..., 7) -> (..., 4, 4) homogeneous matrix; and back (rotation block re-orthonormalized
// only through matrix_to_quat, so pass a proper rotation).
torch::Tensor pose_to_matrix(const torch::Tensor& pose);
torch::Tensor matrix_to_pose(const torch::Tensor& T);
// a ∘ b: if a = pose of A in W and b = pose of B in A, returns the pose of B in W
// (R = Ra Rb, t = Ra tb + ta).                              (..., 7), (..., 7) -> (..., 7)
torch::Tensor pose_compose(const torch::Tensor& a, const torch::Tensor& b);
// Inverse pose (pose of W in A).                            (..., 7) -> (..., 7)
torch::Tensor pose_inverse(const torch::Tensor& pose);
// Pose of `b` expressed in the frame of `a`: pose_inverse(a) ∘ b. Both absolute.
//                                                           (..., 7), (..., 7) -> (..., 7)
torch::Tensor pose_relative(const torch::Tensor& a, const torch::Tensor& b);

// ---- odometry (DESIGN.md §4) --------------------------------------------------------
// u_t = pose of step t in the frame of step t−1, u_0 = identity (the agent has not moved
// before its first frame).                                 (..., T, 7) -> (..., T, 7)
torch::Tensor odometry_from_poses(const torch::Tensor& poses);
// Inverse of the above: p_0 = start, p_t = p_{t−1} ∘ u_t (u_0 is applied to start too,
// so with u_0 = identity p_0 = start).       start (..., 7), odometry (..., T, 7) -> (..., T, 7)
torch::Tensor integrate_odometry(const torch::Tensor& start, const torch::Tensor& odometry);

// ---- relative pose of a query (the Mem-RPE ground truth) ---------------------------
struct RelativePose {
  torch::Tensor translation;  // (..., 3)    query position in the agent's frame
  torch::Tensor rotation;     // (..., 3, 3) query orientation in the agent's frame
};
// Ground truth for a query: pose of `query` (absolute) in the frame of `agent` (absolute),
// i.e. pose_relative(agent, query) as translation + rotation matrix. Leading dims broadcast,
// so agent (1, 7) with queries (Q, 7) gives (Q, 3) and (Q, 3, 3).
RelativePose relative_pose(const torch::Tensor& agent, const torch::Tensor& query);
// The pose decoder's 12 outputs (t (3), R row-major (9)) split.  (..., 12) -> (..., 3), (..., 3, 3)
RelativePose split_pose12(const torch::Tensor& pose12);

// ---- SO(3) projection and metrics ---------------------------------------------------
// Nearest rotation (Frobenius) to M via SVD: U diag(1, 1, det(U Vᵀ)) Vᵀ, so det = +1.
//                                                           (..., 3, 3) -> (..., 3, 3)
torch::Tensor project_to_so3(const torch::Tensor& M);
// Geodesic angle between two rotations, degrees in [0, 180]: acos((tr(R1ᵀR2) − 1) / 2),
// clamped. Inputs must be rotations.                       (..., 3, 3), (..., 3, 3) -> (...)
torch::Tensor geodesic_deg(const torch::Tensor& R1, const torch::Tensor& R2);
// Metric of DESIGN.md §5: geodesic_deg(project_to_so3(R_pred), R_true). R_pred may be the
// decoder's raw 9 outputs reshaped to 3×3.                  (..., 3, 3), (..., 3, 3) -> (...)
torch::Tensor rotation_error_deg(const torch::Tensor& R_pred, const torch::Tensor& R_true);
// ||t_pred − t_true||_2 in metres.                         (..., 3), (..., 3) -> (...)
torch::Tensor translation_error(const torch::Tensor& t_pred, const torch::Tensor& t_true);

}  // namespace chimera::models
