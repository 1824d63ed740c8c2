#pragma once
// Shortest paths on the scene grid for the exploring agent: a cell is navigable
// when a disc of the agent's radius (plus a margin) centred on it is free; paths
// are 8-connected (diagonal moves only between navigable orthogonal neighbours).
#include <cstdint>
#include <utility>
#include <vector>

#include "data/scene.h"

namespace chimera::data {

class GridPlanner {
 public:
  GridPlanner(const Scene& scene, double clearance_m);

  bool navigable(int i, int j) const {
    return i >= 0 && j >= 0 && i < w_ && j < d_ && nav_[static_cast<size_t>(j) * w_ + i];
  }
  // Cells from `from` to `to` (both included), empty if unreachable.
  std::vector<std::pair<int, int>> path(std::pair<int, int> from, std::pair<int, int> to) const;
  // All navigable cells of a room.
  std::vector<std::pair<int, int>> room_cells(int room) const;

 private:
  const Scene& scene_;
  int w_, d_;
  std::vector<uint8_t> nav_;
};

}  // namespace chimera::data
