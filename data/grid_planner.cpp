#include "data/grid_planner.h"

#include <algorithm>
#include <cmath>
#include <queue>

namespace chimera::data {

GridPlanner::GridPlanner(const Scene& scene, double clearance_m)
    : scene_(scene), w_(scene.width()), d_(scene.depth()), nav_(static_cast<size_t>(w_) * d_, 0) {
  for (int j = 0; j < d_; ++j)
    for (int i = 0; i < w_; ++i)
      nav_[static_cast<size_t>(j) * w_ + i] =
          scene.is_free((i + 0.5) * Scene::kCell, (j + 0.5) * Scene::kCell, clearance_m) ? 1 : 0;
}

std::vector<std::pair<int, int>> GridPlanner::path(std::pair<int, int> from, std::pair<int, int> to) const {
  if (!navigable(from.first, from.second) || !navigable(to.first, to.second)) return {};
  // Dijkstra with costs 2 (orthogonal) and 3 (diagonal), integer weights.
  const size_t n = static_cast<size_t>(w_) * d_;
  std::vector<int> dist(n, INT32_MAX), prev(n, -1);
  using Item = std::pair<int, int>;  // (distance, cell)
  std::priority_queue<Item, std::vector<Item>, std::greater<Item>> open;
  const int src = from.second * w_ + from.first, dst = to.second * w_ + to.first;
  dist[src] = 0;
  open.push({0, src});
  while (!open.empty()) {
    auto [du, u] = open.top();
    open.pop();
    if (du != dist[u]) continue;
    if (u == dst) break;
    const int ui = u % w_, uj = u / w_;
    for (int dj = -1; dj <= 1; ++dj)
      for (int di = -1; di <= 1; ++di) {
        if (di == 0 && dj == 0) continue;
        const int vi = ui + di, vj = uj + dj;
        if (!navigable(vi, vj)) continue;
        if (di != 0 && dj != 0 && (!navigable(ui + di, uj) || !navigable(ui, uj + dj))) continue;
        const int v = vj * w_ + vi;
        const int nd = du + ((di != 0 && dj != 0) ? 3 : 2);
        if (nd < dist[v]) {
          dist[v] = nd;
          prev[v] = u;
          open.push({nd, v});
        }
      }
  }
  if (dist[dst] == INT32_MAX) return {};
  std::vector<std::pair<int, int>> cells;
  for (int c = dst; c != -1; c = prev[c]) cells.emplace_back(c % w_, c / w_);
  std::reverse(cells.begin(), cells.end());
  return cells;
}

std::vector<std::pair<int, int>> GridPlanner::room_cells(int room) const {
  int i0, i1, j0, j1;
  scene_.room_bounds(room, i0, i1, j0, j1);
  std::vector<std::pair<int, int>> cells;
  for (int j = j0; j < j1; ++j)
    for (int i = i0; i < i1; ++i)
      if (navigable(i, j)) cells.emplace_back(i, j);
  return cells;
}

}  // namespace chimera::data
