#pragma once
// CPU ray-casting renderer ("2.5-D", Wolfenstein-style): one DDA ray per image
// column through the scene grid finds the wall and any furniture blocks; walls
// are textured procedurally by (room, side), floors and ceilings per pixel by
// inverse projection of each row, blocks drawn far to near with a front face
// and a lit top. Brightness falls off with distance (depth shading) and faces
// normal to x are darker than faces normal to z, so geometry is visible.
//
// Stateless after construction (per-row tables only): one Renderer may be used
// by many threads at once.
#include <cstdint>
#include <vector>

#include "data/camera.h"
#include "data/scene.h"

namespace chimera::data {

class Renderer {
 public:
  explicit Renderer(const Camera& camera);
  const Camera& camera() const { return camera_; }

  // Renders the view from (x, z) at yaw (radians, +y rotation; forward =
  // (−sin yaw, 0, −cos yaw)) into `rgb`: image_size × image_size × 3 bytes, row-major HWC.
  void render(const Scene& scene, double x, double z, double yaw, uint8_t* rgb) const;
  size_t frame_bytes() const { return static_cast<size_t>(camera_.image_size * camera_.image_size * 3); }

 private:
  Camera camera_;
  int size_;
  double f_, c_;
  std::vector<float> row_dist_;   // per row: perpendicular distance of the floor/ceiling point
  std::vector<float> row_shade_;  // per row: depth shading of that point
};

}  // namespace chimera::data
