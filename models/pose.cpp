// Pose math (see pose.h for the conventions).
#include "models/pose.h"

#include <cmath>

namespace chimera::models {
namespace {

using torch::indexing::Ellipsis;
using torch::indexing::Slice;

torch::Tensor translation_of(const torch::Tensor& pose) { return pose.index({Ellipsis, Slice(0, 3)}); }
torch::Tensor quat_of(const torch::Tensor& pose) { return pose.index({Ellipsis, Slice(3, 7)}); }

// Flip quaternions to the w >= 0 hemisphere.
torch::Tensor canonical(const torch::Tensor& q) {
  auto w = q.index({Ellipsis, Slice(0, 1)});
  return torch::where(w < 0, -q, q);
}

// R v for rotation matrices (..., 3, 3) and vectors (..., 3).
torch::Tensor rotate(const torch::Tensor& R, const torch::Tensor& v) {
  return torch::matmul(R, v.unsqueeze(-1)).squeeze(-1);
}

void check_last(const torch::Tensor& x, int64_t n, const char* what) {
  TORCH_CHECK(x.dim() >= 1 && x.size(-1) == n, what, ": expected last dimension ", n, ", got shape ",
              x.sizes());
}
void check_mat3(const torch::Tensor& x, const char* what) {
  TORCH_CHECK(x.dim() >= 2 && x.size(-1) == 3 && x.size(-2) == 3, what, ": expected (..., 3, 3), got ",
              x.sizes());
}

}  // namespace

torch::Tensor quat_normalize(const torch::Tensor& q) {
  check_last(q, 4, "quat_normalize");
  return q / q.norm(2, -1, true).clamp_min(1e-12);
}

torch::Tensor quat_multiply(const torch::Tensor& a, const torch::Tensor& b) {
  check_last(a, 4, "quat_multiply");
  check_last(b, 4, "quat_multiply");
  auto aw = a.select(-1, 0), ax = a.select(-1, 1), ay = a.select(-1, 2), az = a.select(-1, 3);
  auto bw = b.select(-1, 0), bx = b.select(-1, 1), by = b.select(-1, 2), bz = b.select(-1, 3);
  return torch::stack({aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                       aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw},
                      -1);
}

torch::Tensor quat_to_matrix(const torch::Tensor& q_in) {
  auto q = quat_normalize(q_in);
  auto w = q.select(-1, 0), x = q.select(-1, 1), y = q.select(-1, 2), z = q.select(-1, 3);
  auto rows = torch::stack({1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)},
                           -1);
  auto shape = q.sizes().vec();
  shape.back() = 3;
  shape.push_back(3);
  return rows.reshape(shape);
}

torch::Tensor matrix_to_quat(const torch::Tensor& R) {
  check_mat3(R, "matrix_to_quat");
  auto m = [&](int i, int j) { return R.select(-2, i).select(-1, j); };
  auto m00 = m(0, 0), m11 = m(1, 1), m22 = m(2, 2);
  // 4|q_k|^2 for k = w, x, y, z.
  auto q_abs = torch::stack({1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22,
                             1 - m00 - m11 + m22},
                            -1)
                   .clamp_min(0)
                   .sqrt();
  auto a0 = q_abs.select(-1, 0), a1 = q_abs.select(-1, 1), a2 = q_abs.select(-1, 2), a3 = q_abs.select(-1, 3);
  // Row k: 4 q_k q (unnormalized) computed from the k-th largest diagonal combination.
  auto c0 = torch::stack({a0 * a0, m(2, 1) - m(1, 2), m(0, 2) - m(2, 0), m(1, 0) - m(0, 1)}, -1);
  auto c1 = torch::stack({m(2, 1) - m(1, 2), a1 * a1, m(1, 0) + m(0, 1), m(0, 2) + m(2, 0)}, -1);
  auto c2 = torch::stack({m(0, 2) - m(2, 0), m(1, 0) + m(0, 1), a2 * a2, m(1, 2) + m(2, 1)}, -1);
  auto c3 = torch::stack({m(1, 0) - m(0, 1), m(2, 0) + m(0, 2), m(2, 1) + m(1, 2), a3 * a3}, -1);
  auto candidates = torch::stack({c0, c1, c2, c3}, -2) / (2 * q_abs.clamp_min(0.1)).unsqueeze(-1);
  auto best = q_abs.argmax(-1, true);  // (..., 1)
  auto shape = best.sizes().vec();
  shape.push_back(4);
  auto index = best.unsqueeze(-1).expand(shape);  // (..., 1, 4)
  auto q = candidates.gather(-2, index).squeeze(-2);
  return canonical(quat_normalize(q));
}

torch::Tensor yaw_to_quat(const torch::Tensor& yaw) {
  auto half = yaw * 0.5;
  auto zero = torch::zeros_like(yaw);
  return torch::stack({half.cos(), zero, half.sin(), zero}, -1);
}

torch::Tensor identity_pose(at::IntArrayRef shape, const torch::TensorOptions& options) {
  auto s = shape.vec();
  s.push_back(7);
  auto p = torch::zeros(s, options);
  p.index_put_({Ellipsis, 3}, 1.0);
  return p;
}

torch::Tensor pose_to_matrix(const torch::Tensor& pose) {
  check_last(pose, 7, "pose_to_matrix");
  auto R = quat_to_matrix(quat_of(pose));
  auto t = translation_of(pose).unsqueeze(-1);
  auto top = torch::cat({R, t}, -1);  // (..., 3, 4)
  auto bottom_shape = top.sizes().vec();
  bottom_shape[bottom_shape.size() - 2] = 1;
  auto bottom = torch::zeros(bottom_shape, pose.options());
  bottom.index_put_({Ellipsis, 0, 3}, 1.0);
  return torch::cat({top, bottom}, -2);
}

torch::Tensor matrix_to_pose(const torch::Tensor& T) {
  TORCH_CHECK(T.dim() >= 2 && T.size(-1) == 4 && T.size(-2) == 4, "matrix_to_pose: expected (..., 4, 4), got ",
              T.sizes());
  auto R = T.index({Ellipsis, Slice(0, 3), Slice(0, 3)});
  auto t = T.index({Ellipsis, Slice(0, 3), 3});
  return torch::cat({t, matrix_to_quat(R)}, -1);
}

torch::Tensor pose_compose(const torch::Tensor& a, const torch::Tensor& b) {
  check_last(a, 7, "compose");
  check_last(b, 7, "compose");
  auto qa = quat_normalize(quat_of(a));
  auto t = rotate(quat_to_matrix(qa), translation_of(b)) + translation_of(a);
  auto q = canonical(quat_normalize(quat_multiply(qa, quat_of(b))));
  return torch::cat({t, q}, -1);
}

torch::Tensor pose_inverse(const torch::Tensor& pose) {
  check_last(pose, 7, "inverse");
  auto q = quat_normalize(quat_of(pose));
  auto sign = torch::tensor({1.0, -1.0, -1.0, -1.0}, pose.options());
  auto q_inv = canonical(q * sign);
  auto t_inv = -rotate(quat_to_matrix(q_inv), translation_of(pose));
  return torch::cat({t_inv, q_inv}, -1);
}

torch::Tensor pose_relative(const torch::Tensor& a, const torch::Tensor& b) { return pose_compose(pose_inverse(a), b); }

torch::Tensor odometry_from_poses(const torch::Tensor& poses) {
  TORCH_CHECK(poses.dim() >= 2 && poses.size(-1) == 7, "odometry_from_poses: expected (..., T, 7), got ",
              poses.sizes());
  const int64_t T = poses.size(-2);
  auto prev = torch::cat({poses.narrow(-2, 0, 1), poses.narrow(-2, 0, T - 1)}, -2);
  return pose_relative(prev, poses);
}

torch::Tensor integrate_odometry(const torch::Tensor& start, const torch::Tensor& odometry) {
  TORCH_CHECK(odometry.dim() >= 2 && odometry.size(-1) == 7, "integrate_odometry: expected (..., T, 7), got ",
              odometry.sizes());
  check_last(start, 7, "integrate_odometry");
  // Inclusive prefix products u_0 ∘ ... ∘ u_t by a Hillis-Steele scan (composition is
  // associative): ceil(log2 T) batched compositions instead of T sequential ones, which on a GPU
  // cost one launch sequence per step (T = 800: 10 instead of 800).
  const int64_t frames = odometry.size(-2);
  auto prefix = odometry;
  for (int64_t d = 1; d < frames; d *= 2) {
    prefix = torch::cat({prefix.narrow(-2, 0, d),
                         pose_compose(prefix.narrow(-2, 0, frames - d), prefix.narrow(-2, d, frames - d))},
                        -2);
  }
  return pose_compose(start.unsqueeze(-2).expand_as(prefix), prefix);
}

RelativePose relative_pose(const torch::Tensor& agent, const torch::Tensor& query) {
  auto rel = pose_relative(agent, query);
  return {translation_of(rel), quat_to_matrix(quat_of(rel))};
}

RelativePose split_pose12(const torch::Tensor& pose12) {
  check_last(pose12, 12, "split_pose12");
  auto shape = pose12.sizes().vec();
  shape.back() = 3;
  shape.push_back(3);
  return {pose12.index({Ellipsis, Slice(0, 3)}), pose12.index({Ellipsis, Slice(3, 12)}).reshape(shape)};
}

torch::Tensor project_to_so3(const torch::Tensor& M) {
  check_mat3(M, "project_to_so3");
  auto [U, S, Vh] = torch::linalg_svd(M, /*full_matrices=*/false);
  auto d = torch::linalg_det(torch::matmul(U, Vh));  // (...), ±1
  auto ones = torch::ones_like(d);
  auto D = torch::diag_embed(torch::stack({ones, ones, d}, -1));
  return torch::matmul(torch::matmul(U, D), Vh);
}

torch::Tensor geodesic_deg(const torch::Tensor& R1, const torch::Tensor& R2) {
  check_mat3(R1, "geodesic_deg");
  check_mat3(R2, "geodesic_deg");
  auto rel = torch::matmul(R1.transpose(-1, -2), R2);
  auto trace = rel.diagonal(0, -2, -1).sum(-1);
  auto c = ((trace - 1) * 0.5).clamp(-1.0, 1.0);
  return torch::acos(c) * (180.0 / M_PI);
}

torch::Tensor rotation_error_deg(const torch::Tensor& R_pred, const torch::Tensor& R_true) {
  return geodesic_deg(project_to_so3(R_pred), R_true);
}

torch::Tensor translation_error(const torch::Tensor& t_pred, const torch::Tensor& t_true) {
  check_last(t_pred, 3, "translation_error");
  check_last(t_true, 3, "translation_error");
  return (t_pred - t_true).norm(2, -1);
}

}  // namespace chimera::models
