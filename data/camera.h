#pragma once
// The simulator's fixed pinhole camera (documented in data/SCHEMA.md).
// Image rows go down, columns right; pixel (r, c) has its centre at (c + 0.5, r + 0.5).
// A camera-frame point (x right, y up, −z forward) projects to
//   u = cx + fx · x / (−z),   v = cy − fy · y / (−z).
// The camera sits at the agent's position, camera_height above the floor, looking
// horizontally along the agent's forward direction (no pitch, no roll).
#include <cmath>
#include <cstdint>

namespace chimera::data {

struct Camera {
  int64_t image_size = 112;     // square images, side in pixels
  double hfov_deg = 90.0;       // horizontal (= vertical) field of view
  double camera_height = 1.25;  // metres above the floor

  double focal() const { return 0.5 * image_size / std::tan(0.5 * hfov_deg * M_PI / 180.0); }  // fx = fy
  double center() const { return 0.5 * image_size; }                                           // cx = cy
};

}  // namespace chimera::data
