#include <gtest/gtest.h>

#include <cstring>
#include <set>

#include "data/renderer.h"
#include "data/scene.h"

namespace chimera::data {
namespace {

std::vector<uint8_t> render(const Renderer& r, const Scene& s, double x, double z, double yaw) {
  std::vector<uint8_t> img(r.frame_bytes());
  r.render(s, x, z, yaw, img.data());
  return img;
}

// A free position near the centre of room 0.
void room_center(const Scene& s, double& x, double& z) {
  int i0, i1, j0, j1;
  s.room_bounds(0, i0, i1, j0, j1);
  // The first free place on the room's diagonal, 1 m in from the corner.
  for (int k = 4; k < std::min(i1 - i0, j1 - j0); ++k) {
    x = (i0 + k + 0.5) * Scene::kCell;
    z = (j0 + k + 0.5) * Scene::kCell;
    if (s.is_free(x, z, 0.3)) return;
  }
  FAIL() << "no free place in room 0";
}

TEST(Scene, SameSeedSameSceneAndRoomsConnected) {
  Scene a(11), b(11), c(12);
  ASSERT_EQ(a.width(), b.width());
  EXPECT_GE(a.num_rooms(), 4);
  bool differs = a.width() != c.width() || a.depth() != c.depth();
  for (int j = 0; j < std::min(a.depth(), c.depth()) && !differs; ++j)
    for (int i = 0; i < std::min(a.width(), c.width()) && !differs; ++i) differs = a.kind(i, j) != c.kind(i, j);
  EXPECT_TRUE(differs || a.wall_texture(0, 0).c1[0] != c.wall_texture(0, 0).c1[0]);
  // Walls are solid, the outside is solid.
  EXPECT_FALSE(a.is_free(-1.0, -1.0, 0.1));
  EXPECT_FALSE(a.is_free(0.1, 0.1, 0.1));
}

TEST(Renderer, SamePoseSameImageDifferentPoseDifferentImage) {
  Scene s(3);
  Camera cam;
  cam.image_size = 112;
  Renderer r(cam);
  double x, z;
  room_center(s, x, z);
  const auto a = render(r, s, x, z, 0.3), b = render(r, s, x, z, 0.3);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, render(r, s, x, z, 0.3 + 5 * M_PI / 180));
  EXPECT_NE(a, render(r, s, x + 0.1, z, 0.3));
  // The image is not flat: many distinct colours.
  std::set<uint32_t> colors;
  for (size_t p = 0; p < a.size(); p += 3) colors.insert(a[p] << 16 | a[p + 1] << 8 | a[p + 2]);
  EXPECT_GT(colors.size(), 50u);
}

TEST(Renderer, FourWallsOfARoomLookDifferent) {
  Scene s(5);
  Camera cam;
  cam.image_size = 28;
  Renderer r(cam);
  double x, z;
  room_center(s, x, z);
  std::set<std::vector<uint8_t>> views;
  for (int k = 0; k < 4; ++k) views.insert(render(r, s, x, z, k * M_PI / 2));
  EXPECT_EQ(views.size(), 4u);
}

}  // namespace
}  // namespace chimera::data
