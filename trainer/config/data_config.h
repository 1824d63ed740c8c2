#pragma once
// Simulator and data-loading settings (`data.*`).
// Each struct lists its fields once in `visit` (YAML read/write, overrides and
// key listing all reuse it) and checks itself in `validate`; cross-area checks
// live in Config::validate (config.cpp).
#include <cstdint>
#include <string>
#include <vector>

#include "data/odometry_error_options.h"
#include "trainer/config/validator.h"

namespace chimera::config {

struct DataConfig {
  std::string train = "datasets/train.h5";  // episode file or directory of shards
  std::string val = "datasets/val.h5";
  std::string test = "datasets/test.h5";
  // --- chimera simulate ---
  std::string split = "train";  // train | val | test (disjoint scene-seed ranges)
  std::string out = "";         // output file; empty = the path of `split` above
  int64_t episodes = 1000;
  int64_t episode_length = 800;
  int64_t alt_per_episode = 200;  // alternative (never observed) query views per episode
  double alt_radius_m = 1.0;
  double forward_m = 0.10;  // test shift: 0.25
  double turn_deg = 5.0;    // test shift: 10
  double odometry_noise = 0.0;  // std of Gaussian noise on odometry translation (m) and angle (rad)
  data::OdometryErrorOptions odometry_error;  // data/odometry_error.h; all zero = exact odometry
  int64_t image_size = 112;
  double hfov_deg = 90.0;        // pinhole camera field of view (fx = fy = S/2 / tan(hfov/2))
  double camera_height_m = 1.25;
  double agent_radius_m = 0.15;  // collision radius of the exploring agent
  int64_t seed = 0;
  int64_t threads = 0;       // 0 = all cores
  int64_t compression = 0;   // gzip level for frames, 0 = none
  // --- loaders ---
  int64_t loader_threads = 2;
  int64_t prefetch_batches = 4;
  int64_t chunk_cache_mb = 64;
  std::string uneven = "pad";  // pad | drop: how ranks get equal step counts

  template <class V>
  void visit(V& v) {
    v.field("train", train, "training episodes (HDF5 file or directory of shards)");
    v.field("val", val, "validation episodes");
    v.field("test", test, "test episodes");
    v.field("split", split, "simulate: which split to generate (train|val|test)");
    v.field("out", out, "simulate: output path (default: the path of the split)");
    v.field("episodes", episodes, "simulate: number of episodes");
    v.field("episode_length", episode_length, "simulate: steps per episode");
    v.field("alt_per_episode", alt_per_episode, "simulate: alternative query views per episode");
    v.field("alt_radius_m", alt_radius_m, "simulate: max distance of an alternative view to a visited pose");
    v.field("forward_m", forward_m, "simulate: forward step in metres (train 0.10, test shift 0.25)");
    v.field("turn_deg", turn_deg, "simulate: turn step in degrees (train 5, test shift 10)");
    v.field("odometry_noise", odometry_noise, "simulate: std of white Gaussian odometry noise (see odometry_error)");
    v.section("odometry_error", odometry_error);
    v.field("image_size", image_size, "image side in pixels");
    v.field("hfov_deg", hfov_deg, "simulate: horizontal field of view of the pinhole camera (degrees)");
    v.field("camera_height_m", camera_height_m, "simulate: camera height above the floor (m)");
    v.field("agent_radius_m", agent_radius_m, "simulate: collision radius of the agent (m)");
    v.field("seed", seed, "simulate: base seed");
    v.field("threads", threads, "simulate: render threads (0 = all cores)");
    v.field("compression", compression, "simulate: gzip level of image datasets (0 = none)");
    v.field("loader_threads", loader_threads, "background batch-assembly threads");
    v.field("prefetch_batches", prefetch_batches, "batches prepared ahead");
    v.field("chunk_cache_mb", chunk_cache_mb, "HDF5 chunk cache per open file");
    v.field("uneven", uneven, "pad|drop: how ranks get equal numbers of steps");
  }
  void validate(const Validator& c) const {
    c.one_of("split", split, {"train", "val", "test"});
    c.in_range<int64_t>("episodes", episodes, 1, 1000000);
    c.in_range<int64_t>("seed", seed, 0, 999999);
    c.require(hfov_deg > 0 && hfov_deg < 170, "hfov_deg", "must be in (0, 170)", hfov_deg);
    c.require(camera_height_m > 0 && camera_height_m < 2.5, "camera_height_m", "must be in (0, 2.5) (ceiling at 2.5 m)",
              camera_height_m);
    c.require(agent_radius_m > 0 && agent_radius_m <= 0.3, "agent_radius_m", "must be in (0, 0.3]", agent_radius_m);
    c.positive("episode_length", episode_length);
    c.non_negative("alt_per_episode", alt_per_episode);
    c.positive("alt_radius_m", alt_radius_m);
    c.positive("forward_m", forward_m);
    c.positive("turn_deg", turn_deg);
    c.non_negative("odometry_noise", odometry_noise);
    const Validator e = c.section("odometry_error");
    const auto& err = odometry_error;
    e.require(err.scale_std >= 0 && err.scale_std < 0.5, "scale_std", "must be in [0, 0.5)", err.scale_std);
    e.require(err.turn_scale_std >= 0 && err.turn_scale_std < 0.5, "turn_scale_std", "must be in [0, 0.5)",
              err.turn_scale_std);
    e.non_negative("yaw_drift_std", err.yaw_drift_std);
    e.non_negative("rot_per_rad", err.rot_per_rad);
    e.non_negative("rot_per_m", err.rot_per_m);
    e.non_negative("trans_per_m", err.trans_per_m);
    e.non_negative("trans_per_rad", err.trans_per_rad);
    c.require(image_size % 14 == 0 && image_size > 0, "image_size", "must be a positive multiple of 14",
              image_size);
    c.non_negative("threads", threads);
    c.in_range<int64_t>("compression", compression, 0, 9);
    c.in_range<int64_t>("loader_threads", loader_threads, 1, 256);
    c.positive("prefetch_batches", prefetch_batches);
    c.positive("chunk_cache_mb", chunk_cache_mb);
    c.one_of("uneven", uneven, {"pad", "drop"});
  }
};

}  // namespace chimera::config
