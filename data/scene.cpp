#include "data/scene.h"

#include <algorithm>
#include <cmath>
#include <numeric>

namespace chimera::data {
namespace {

void random_color(Rng& rng, float* c, float lo, float hi) {
  for (int k = 0; k < 3; ++k) c[k] = static_cast<float>(rng.uniform(lo, hi));
}

// Disjoint-set forest over rooms (for the random spanning tree of doors).
int find(std::vector<int>& parent, int x) {
  while (parent[x] != x) x = parent[x] = parent[parent[x]];
  return x;
}

}  // namespace

Scene::Scene(uint64_t seed) : seed_(seed) { generate(); }

void Scene::generate() {
  Rng rng(mix_seed(seed_, 0x5CE7E));
  rooms_x_ = static_cast<int>(rng.uniform_int(2, 3));
  rooms_z_ = static_cast<int>(rng.uniform_int(2, 3));
  num_rooms_ = rooms_x_ * rooms_z_;
  xb_ = {0};
  for (int a = 0; a < rooms_x_; ++a) xb_.push_back(xb_.back() + static_cast<int>(rng.uniform_int(12, 22)) + 1);
  zb_ = {0};
  for (int b = 0; b < rooms_z_; ++b) zb_.push_back(zb_.back() + static_cast<int>(rng.uniform_int(12, 22)) + 1);
  width_ = xb_.back() + 1;
  depth_ = zb_.back() + 1;
  kinds_.assign(static_cast<size_t>(width_) * depth_, CellKind::kWall);
  ids_.assign(kinds_.size(), 0);
  rooms_.assign(kinds_.size(), 0);
  auto room_index = [&](int a, int b) { return a * rooms_z_ + b; };
  for (int a = 0; a < rooms_x_; ++a)
    for (int b = 0; b < rooms_z_; ++b)
      for (int i = xb_[a] + 1; i < xb_[a + 1]; ++i)
        for (int j = zb_[b] + 1; j < zb_[b + 1]; ++j) {
          kinds_[index(i, j)] = CellKind::kFree;
          ids_[index(i, j)] = static_cast<int16_t>(room_index(a, b));
        }
  // Wall cells take the room on their low side (x or z), clamped to the grid.
  for (int j = 0; j < depth_; ++j)
    for (int i = 0; i < width_; ++i) {
      const int a = std::min<int>(rooms_x_ - 1, static_cast<int>(std::upper_bound(xb_.begin(), xb_.end(), i) - xb_.begin()) - 1);
      const int b = std::min<int>(rooms_z_ - 1, static_cast<int>(std::upper_bound(zb_.begin(), zb_.end(), j) - zb_.begin()) - 1);
      rooms_[index(i, j)] = static_cast<int16_t>(room_index(std::max(a, 0), std::max(b, 0)));
    }

  // Doors: shuffle all adjacencies, keep those joining two components (spanning
  // tree) and, with probability 0.3, the others (loops).
  struct Adjacency {
    int a, b;
    bool along_x;  // true: between (a, b) and (a+1, b)
  };
  std::vector<Adjacency> adj;
  for (int a = 0; a < rooms_x_; ++a)
    for (int b = 0; b < rooms_z_; ++b) {
      if (a + 1 < rooms_x_) adj.push_back({a, b, true});
      if (b + 1 < rooms_z_) adj.push_back({a, b, false});
    }
  for (size_t k = adj.size(); k > 1; --k) std::swap(adj[k - 1], adj[rng.uniform_int(0, static_cast<int64_t>(k) - 1)]);
  std::vector<int> parent(num_rooms_);
  std::iota(parent.begin(), parent.end(), 0);
  constexpr int kDoor = 4;  // cells (1 m)
  for (const auto& e : adj) {
    const int r0 = room_index(e.a, e.b);
    const int r1 = e.along_x ? room_index(e.a + 1, e.b) : room_index(e.a, e.b + 1);
    const int p0 = find(parent, r0), p1 = find(parent, r1);
    const bool tree = p0 != p1;
    if (!tree && !rng.bernoulli(0.3)) continue;
    parent[p0] = p1;
    if (e.along_x) {
      const int i = xb_[e.a + 1];
      const int j = static_cast<int>(rng.uniform_int(zb_[e.b] + 2, zb_[e.b + 1] - 2 - kDoor));
      for (int d = 0; d < kDoor; ++d) {
        kinds_[index(i, j + d)] = CellKind::kFree;
        ids_[index(i, j + d)] = static_cast<int16_t>(r0);
      }
    } else {
      const int j = zb_[e.b + 1];
      const int i = static_cast<int>(rng.uniform_int(xb_[e.a] + 2, xb_[e.a + 1] - 2 - kDoor));
      for (int d = 0; d < kDoor; ++d) {
        kinds_[index(i + d, j)] = CellKind::kFree;
        ids_[index(i + d, j)] = static_cast<int16_t>(r0);
      }
    }
  }

  // Per-room colours and the four wall textures (side 0: face seen looking +x,
  // 1: looking −x, 2: looking +z, 3: looking −z).
  textures_.resize(static_cast<size_t>(num_rooms_) * 4);
  floor_.resize(num_rooms_);
  ceiling_.resize(num_rooms_);
  for (int r = 0; r < num_rooms_; ++r) {
    random_color(rng, floor_[r].c, 40, 170);
    random_color(rng, ceiling_[r].c, 170, 245);
    for (int s = 0; s < 4; ++s) {
      WallTexture& t = textures_[r * 4 + s];
      random_color(rng, t.c1, 30, 230);
      for (int k = 0; k < 3; ++k) t.c2[k] = static_cast<float>(std::clamp(t.c1[k] + rng.uniform(-90, 90), 0.0, 255.0));
      random_color(rng, t.c3, 0, 255);
      t.pattern = static_cast<int>(rng.uniform_int(0, 4));
      t.freq = static_cast<float>(rng.uniform(1.0, 5.0));
      const double u = rng.uniform(0.0, 5.0);
      t.u0 = static_cast<float>(u);
      t.u1 = static_cast<float>(u + rng.uniform(0.4, 1.2));
      const double v = rng.uniform(0.6, 1.6);
      t.v0 = static_cast<float>(v);
      t.v1 = static_cast<float>(v + rng.uniform(0.3, 0.8));
    }
  }
  // Panels are placed along each face in world coordinates: shift them into the room's span.
  for (int a = 0; a < rooms_x_; ++a)
    for (int b = 0; b < rooms_z_; ++b) {
      const int r = room_index(a, b);
      for (int s = 0; s < 4; ++s) {
        WallTexture& t = textures_[r * 4 + s];
        const bool along_z = s < 2;  // faces normal to x run along z
        const double lo = (along_z ? zb_[b] + 1 : xb_[a] + 1) * kCell;
        const double hi = (along_z ? zb_[b + 1] : xb_[a + 1]) * kCell;
        const double span = std::max(0.5, hi - lo - (t.u1 - t.u0));
        const double off = lo + std::fmod(static_cast<double>(t.u0), span);
        t.u1 = static_cast<float>(off + (t.u1 - t.u0));
        t.u0 = static_cast<float>(off);
      }
    }

  // Furniture: 0–3 blocks per room, 2–5 cells a side, 3 cells away from every wall.
  for (int a = 0; a < rooms_x_; ++a)
    for (int b = 0; b < rooms_z_; ++b) {
      const int n = static_cast<int>(rng.uniform_int(0, 3));
      for (int k = 0; k < n; ++k) {
        const int sx = static_cast<int>(rng.uniform_int(2, 5)), sz = static_cast<int>(rng.uniform_int(2, 5));
        const int i_lo = xb_[a] + 4, i_hi = xb_[a + 1] - 4 - sx;
        const int j_lo = zb_[b] + 4, j_hi = zb_[b + 1] - 4 - sz;
        if (i_hi < i_lo || j_hi < j_lo) continue;
        const int i0 = static_cast<int>(rng.uniform_int(i_lo, i_hi));
        const int j0 = static_cast<int>(rng.uniform_int(j_lo, j_hi));
        Block blk;
        blk.height = static_cast<float>(rng.uniform(0.4, 1.1));
        random_color(rng, blk.face, 20, 235);
        for (int c = 0; c < 3; ++c) blk.top[c] = std::min(255.0f, blk.face[c] * 0.6f + 90.0f);
        bool clear = true;  // keep one free cell between blocks
        for (int i = i0 - 1; i <= i0 + sx && clear; ++i)
          for (int j = j0 - 1; j <= j0 + sz && clear; ++j) clear = kinds_[index(i, j)] == CellKind::kFree;
        if (!clear) continue;
        const int id = static_cast<int>(blocks_.size());
        blocks_.push_back(blk);
        for (int i = i0; i < i0 + sx; ++i)
          for (int j = j0; j < j0 + sz; ++j) {
            kinds_[index(i, j)] = CellKind::kBlock;
            ids_[index(i, j)] = static_cast<int16_t>(id);
          }
      }
    }
}

bool Scene::is_free(double x, double z, double radius) const {
  const int i0 = static_cast<int>(std::floor((x - radius) / kCell));
  const int i1 = static_cast<int>(std::floor((x + radius) / kCell));
  const int j0 = static_cast<int>(std::floor((z - radius) / kCell));
  const int j1 = static_cast<int>(std::floor((z + radius) / kCell));
  for (int j = j0; j <= j1; ++j)
    for (int i = i0; i <= i1; ++i) {
      if (kind(i, j) == CellKind::kFree) continue;
      // Distance from the point to the cell's square.
      const double dx = std::max({i * kCell - x, 0.0, x - (i + 1) * kCell});
      const double dz = std::max({j * kCell - z, 0.0, z - (j + 1) * kCell});
      if (dx * dx + dz * dz < radius * radius) return false;
    }
  return true;
}

bool Scene::segment_free(double x0, double z0, double x1, double z1, double radius) const {
  const double len = std::hypot(x1 - x0, z1 - z0);
  const int n = std::max(1, static_cast<int>(std::ceil(len / (kCell * 0.25))));
  for (int k = 0; k <= n; ++k) {
    const double s = static_cast<double>(k) / n;
    if (!is_free(x0 + s * (x1 - x0), z0 + s * (z1 - z0), radius)) return false;
  }
  return true;
}

int Scene::room_at(double x, double z) const {
  const int i = static_cast<int>(std::floor(x / kCell)), j = static_cast<int>(std::floor(z / kCell));
  return kind(i, j) == CellKind::kFree ? id(i, j) : -1;
}

void Scene::room_bounds(int r, int& i0, int& i1, int& j0, int& j1) const {
  const int a = r / rooms_z_, b = r % rooms_z_;
  i0 = xb_[a] + 1;
  i1 = xb_[a + 1];
  j0 = zb_[b] + 1;
  j1 = zb_[b + 1];
}

}  // namespace chimera::data
