#pragma once
// A procedural indoor scene generated from a seed: a grid of 2–3 × 2–3 rooms
// (3–5.5 m each) separated by one-cell walls, joined by 1 m doors (a random
// spanning tree of the room grid plus a few extra doors, so every room is
// reachable), furniture-like blocks inside rooms (0.4–1.1 m high, never on the
// 0.75 m ring along the walls, so rooms stay connected), and per-room floor and
// ceiling colours. Every wall face has its own texture, chosen by (room, side):
// the four walls of every room look different, so places are recognizable.
//
// World frame: x right, y up, z; the floor is the plane y = 0, the scene covers
// x ∈ [0, width·kCell), z ∈ [0, depth·kCell). Cell (i, j) spans
// [i·kCell, (i+1)·kCell) × [j·kCell, (j+1)·kCell).
#include <cstdint>
#include <vector>

#include "data/rng.h"

namespace chimera::data {

// A wall face's procedural texture: two colours mixed by a pattern, plus one
// rectangular panel ("poster") of a third colour at a fixed place on the face.
struct WallTexture {
  float c1[3], c2[3], c3[3];  // RGB in [0, 255]
  int pattern = 0;             // 0 stripes, 1 bands, 2 checker, 3 bricks, 4 diagonal
  float freq = 2.0f;           // pattern cycles per metre
  float u0 = 0, u1 = 0, v0 = 0, v1 = 0;  // panel: u along the face (world metres), v height
};

// A furniture-like box occupying whole cells.
struct Block {
  float height = 0.8f;
  float face[3], top[3];
};

enum class CellKind : uint8_t { kFree = 0, kWall = 1, kBlock = 2 };

class Scene {
 public:
  static constexpr double kCell = 0.25;       // metres per grid cell
  static constexpr double kWallHeight = 2.5;  // floor to ceiling, metres

  explicit Scene(uint64_t seed);

  int width() const { return width_; }  // cells along x
  int depth() const { return depth_; }  // cells along z
  uint64_t seed() const { return seed_; }
  int num_rooms() const { return num_rooms_; }

  CellKind kind(int i, int j) const {
    if (i < 0 || j < 0 || i >= width_ || j >= depth_) return CellKind::kWall;
    return kinds_[index(i, j)];
  }
  // Room of a free cell (door cells belong to one of their two rooms); block index of a block cell.
  int id(int i, int j) const { return ids_[index(i, j)]; }
  // Room of any in-bounds cell (free, block, door; wall cells: a neighbouring room). Clamped.
  int room(int i, int j) const {
    i = i < 0 ? 0 : (i >= width_ ? width_ - 1 : i);
    j = j < 0 ? 0 : (j >= depth_ ? depth_ - 1 : j);
    return rooms_[index(i, j)];
  }
  const WallTexture& wall_texture(int room, int side) const { return textures_[room * 4 + side]; }
  const Block& block(int b) const { return blocks_[b]; }
  const float* floor_color(int room) const { return floor_[room].c; }
  const float* ceiling_color(int room) const { return ceiling_[room].c; }

  // True if a disc of `radius` metres at (x, z) touches no wall or block.
  bool is_free(double x, double z, double radius) const;
  // True if a disc of `radius` moved in a straight line from (x0, z0) to (x1, z1) stays free.
  bool segment_free(double x0, double z0, double x1, double z1, double radius) const;
  // Room containing (x, z), or −1 outside every room's free space.
  int room_at(double x, double z) const;
  // Cell bounds of room r's interior: [i0, i1) × [j0, j1).
  void room_bounds(int r, int& i0, int& i1, int& j0, int& j1) const;

 private:
  struct Color {
    float c[3];
  };
  size_t index(int i, int j) const { return static_cast<size_t>(j) * width_ + i; }
  void generate();

  uint64_t seed_;
  int width_ = 0, depth_ = 0, rooms_x_ = 0, rooms_z_ = 0, num_rooms_ = 0;
  std::vector<int> xb_, zb_;  // wall lines (cell indices) between rooms
  std::vector<CellKind> kinds_;
  std::vector<int16_t> ids_;
  std::vector<int16_t> rooms_;
  std::vector<WallTexture> textures_;
  std::vector<Block> blocks_;
  std::vector<Color> floor_, ceiling_;
};

}  // namespace chimera::data
