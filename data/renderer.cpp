#include "data/renderer.h"

#include <algorithm>
#include <cmath>

namespace chimera::data {
namespace {

constexpr float kFalloff = 0.09f;  // depth shading: brightness exp(-kFalloff · distance)
constexpr float kXFace = 0.78f;    // faces normal to x are darker

inline float fract(float v) { return v - std::floor(v); }

inline void put(uint8_t* px, const float* c, float s) {
  for (int k = 0; k < 3; ++k) {
    const float v = c[k] * s;
    px[k] = static_cast<uint8_t>(v >= 255.f ? 255.f : (v <= 0.f ? 0.f : v));
  }
}

inline void wall_color(const WallTexture& t, float u, float v, float* out) {
  if (u >= t.u0 && u <= t.u1 && v >= t.v0 && v <= t.v1) {
    std::copy(t.c3, t.c3 + 3, out);
    return;
  }
  int on = 0;
  switch (t.pattern) {
    case 0: on = static_cast<int>(u * t.freq * 2.f) & 1; break;
    case 1: on = static_cast<int>(v * t.freq * 2.f) & 1; break;
    case 2: on = (static_cast<int>(u * t.freq) + static_cast<int>(v * t.freq)) & 1; break;
    case 3: {
      const int row = static_cast<int>(v * 4.f);
      const float uu = u * 2.f + (row & 1) * 0.5f;
      on = (fract(v * 4.f) < 0.12f || fract(uu) < 0.06f) ? 1 : 0;
      break;
    }
    default: on = static_cast<int>((u + v) * t.freq * 1.5f) & 1; break;
  }
  const float* c = on ? t.c2 : t.c1;
  std::copy(c, c + 3, out);
}

struct BlockSpan {
  int block;
  float t_in, t_out;
  bool x_face;
};

}  // namespace

Renderer::Renderer(const Camera& camera)
    : camera_(camera), size_(static_cast<int>(camera.image_size)), f_(camera.focal()), c_(camera.center()) {
  row_dist_.resize(size_);
  row_shade_.resize(size_);
  const double up = Scene::kWallHeight - camera_.camera_height;
  for (int r = 0; r < size_; ++r) {
    const double dy = (r + 0.5) - c_;  // > 0 below the horizon
    const double d = dy < 0 ? f_ * up / -dy : (dy > 0 ? f_ * camera_.camera_height / dy : 1e6);
    row_dist_[r] = static_cast<float>(d);
    row_shade_[r] = std::exp(-kFalloff * static_cast<float>(d));
  }
}

void Renderer::render(const Scene& scene, double x, double z, double yaw, uint8_t* rgb) const {
  const int S = size_;
  const float hc = static_cast<float>(camera_.camera_height);
  const float H = static_cast<float>(Scene::kWallHeight);
  const float f = static_cast<float>(f_), cy = static_cast<float>(c_);
  const double fx = -std::sin(yaw), fz = -std::cos(yaw);  // forward
  const double rx = std::cos(yaw), rz = -std::sin(yaw);   // right
  const double inv_cell = 1.0 / Scene::kCell;
  const double gx = x * inv_cell, gz = z * inv_cell;
  BlockSpan spans[8];

  for (int col = 0; col < S; ++col) {
    const double a = ((col + 0.5) - c_) / f_;
    const double dx = fx + rx * a, dz = fz + rz * a;  // forward component 1: t = depth
    int mx = static_cast<int>(std::floor(gx)), mz = static_cast<int>(std::floor(gz));
    const int sx = dx < 0 ? -1 : 1, sz = dz < 0 ? -1 : 1;
    const double ddx = dx == 0 ? 1e30 : Scene::kCell / std::abs(dx);
    const double ddz = dz == 0 ? 1e30 : Scene::kCell / std::abs(dz);
    double side_x = (dx < 0 ? (gx - mx) : (mx + 1 - gx)) * ddx;
    double side_z = (dz < 0 ? (gz - mz) : (mz + 1 - gz)) * ddz;
    int nspans = 0, cur_block = -1;
    double t_wall = 1e3;
    bool wall_x = false;
    int wall_room = 0, wall_side = 0;
    for (int it = 0; it < 4096; ++it) {
      const int px = mx, pz = mz;
      double t;
      bool x_face;
      if (side_x < side_z) {
        t = side_x;
        side_x += ddx;
        mx += sx;
        x_face = true;
      } else {
        t = side_z;
        side_z += ddz;
        mz += sz;
        x_face = false;
      }
      const CellKind k = scene.kind(mx, mz);
      const int id = k == CellKind::kBlock ? scene.id(mx, mz) : -1;
      if (cur_block >= 0 && id != cur_block) {
        spans[nspans - 1].t_out = static_cast<float>(t);
        cur_block = -1;
      }
      if (k == CellKind::kBlock && cur_block < 0 && nspans < 8) {
        spans[nspans++] = {id, static_cast<float>(t), static_cast<float>(t), x_face};
        cur_block = id;
      }
      if (k == CellKind::kWall) {
        t_wall = t;
        wall_x = x_face;
        wall_room = scene.room(px, pz);
        wall_side = x_face ? (sx > 0 ? 0 : 1) : (sz > 0 ? 2 : 3);
        break;
      }
    }
    const float tw = static_cast<float>(std::max(t_wall, 1e-4));
    const float y_top = cy - f * (H - hc) / tw, y_bot = cy + f * hc / tw;
    const float u_wall = static_cast<float>(wall_x ? z + t_wall * dz : x + t_wall * dx);
    const float wall_shade = std::exp(-kFalloff * tw) * (wall_x ? kXFace : 1.f);
    const WallTexture& tex = scene.wall_texture(wall_room, wall_side);
    float c[3];
    for (int r = 0; r < S; ++r) {
      uint8_t* out = rgb + (static_cast<size_t>(r) * S + col) * 3;
      const float yc = r + 0.5f;
      if (yc < y_top || yc >= y_bot) {
        const float d = row_dist_[r];
        const float wx = static_cast<float>(x + d * dx), wz = static_cast<float>(z + d * dz);
        const int room = scene.room(static_cast<int>(wx * inv_cell), static_cast<int>(wz * inv_cell));
        if (yc < y_top) {  // ceiling: light panels on a 1 m grid
          const float s = (fract(wx) < 0.06f || fract(wz) < 0.06f) ? 0.8f : 1.f;
          put(out, scene.ceiling_color(room), row_shade_[r] * s);
        } else {  // floor: 0.5 m tiles
          const int tile = (static_cast<int>(wx * 2.f) + static_cast<int>(wz * 2.f)) & 1;
          put(out, scene.floor_color(room), row_shade_[r] * (tile ? 0.82f : 1.f));
        }
      } else {
        const float v = hc + (cy - yc) * tw / f;
        wall_color(tex, u_wall, v, c);
        put(out, c, wall_shade);
      }
    }
    // Blocks, far to near: the front face, then the visible top (the camera is above every block).
    for (int b = nspans - 1; b >= 0; --b) {
      const BlockSpan& sp = spans[b];
      const Block& blk = scene.block(sp.block);
      const float ti = std::max(sp.t_in, 1e-3f), to = std::max(sp.t_out, ti);
      const float y_face_top = cy + f * (hc - blk.height) / ti, y_face_bot = cy + f * hc / ti;
      const float y_top_far = cy + f * (hc - blk.height) / to;
      const float face_shade = std::exp(-kFalloff * ti) * (sp.x_face ? kXFace : 1.f);
      const float top_shade = std::exp(-kFalloff * 0.5f * (ti + to)) * 1.05f;
      const int r0 = std::max(0, static_cast<int>(std::ceil(y_top_far - 0.5f)));
      const int r1 = std::min(S, static_cast<int>(std::ceil(y_face_bot - 0.5f)));
      for (int r = r0; r < r1; ++r) {
        uint8_t* out = rgb + (static_cast<size_t>(r) * S + col) * 3;
        const float yc = r + 0.5f;
        if (yc < y_face_top) {
          put(out, blk.top, top_shade);
        } else {
          const float v = hc - (yc - cy) * ti / f;
          put(out, blk.face, face_shade * (fract(v * 3.f) < 0.08f ? 0.6f : 1.f));
        }
      }
    }
  }
}

}  // namespace chimera::data
