#pragma once
// The odometry-error model's settings (data/odometry_error.h has the model), light enough for the
// config tree (`data.odometry_error.*`), which visits them like its own sections.
namespace chimera::data {

struct OdometryErrorOptions {
  double scale_std = 0.0;       // per-episode translation scale error (fraction)
  double turn_scale_std = 0.0;  // per-episode turn scale error (fraction)
  double yaw_drift_std = 0.0;   // per-episode heading drift per metre driven (rad/m)
  double rot_per_rad = 0.0;     // per-step turn noise per radian turned
  double rot_per_m = 0.0;       // per-step turn noise per metre driven (rad/m)
  double trans_per_m = 0.0;     // per-step translation noise per metre driven
  double trans_per_rad = 0.0;   // per-step translation noise per radian turned (m/rad)

  bool enabled() const {
    return scale_std > 0 || turn_scale_std > 0 || yaw_drift_std > 0 || rot_per_rad > 0 || rot_per_m > 0 ||
           trans_per_m > 0 || trans_per_rad > 0;
  }

  template <class V>
  void visit(V& v) {
    v.field("scale_std", scale_std, "per-episode translation scale error, std (fraction: 0.03 = 3 %)");
    v.field("turn_scale_std", turn_scale_std, "per-episode turn scale error, std (fraction)");
    v.field("yaw_drift_std", yaw_drift_std, "per-episode heading drift per metre driven, std (rad/m)");
    v.field("rot_per_rad", rot_per_rad, "per-step turn noise std per radian turned");
    v.field("rot_per_m", rot_per_m, "per-step turn noise std per metre driven (rad/m)");
    v.field("trans_per_m", trans_per_m, "per-step translation noise std per metre driven");
    v.field("trans_per_rad", trans_per_rad, "per-step translation noise std per radian turned (m/rad)");
  }
};

}  // namespace chimera::data
