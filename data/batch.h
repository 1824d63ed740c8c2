#pragma once
// What the loaders hand to the training loops. Shapes: B samples, T steps
// (one T per batch), Q queries per step, S image side. All CPU tensors (pinned when the loader
// pins). Images stay uint8 channel-last as stored in the episode files, a quarter of the float32
// bytes to copy to the device: data::normalize_on_device (image_norm.h) copies and normalizes them
// there, to (..., 3, S, S) float32; pass QuerySet::valid for the query images (padding -> 0).
#include <torch/torch.h>

#include <cstdint>
#include <vector>

namespace chimera::data {

// Queries answered from the memory after observing window frames 0..step.
struct QuerySet {
  int64_t step = 0;           // memory step s (0-based index into the window)
  torch::Tensor images;       // (B, Q, S, S, 3) uint8 RGB as stored; padding entries are 0
  torch::Tensor translation;  // (B, Q, 3) float32: query position in the agent's frame at step s
  torch::Tensor rotation;     // (B, Q, 3, 3) float32: query orientation in that frame
  torch::Tensor is_alt;       // (B, Q) bool: true = alternative view, false = an observed frame
  torch::Tensor valid;        // (B, Q) bool: false = padding (fewer eligible queries than Q)
  torch::Tensor frame_index;  // (B, Q) int64: window index of observed queries, −1 for alt/padding
};

struct Batch {
  int64_t length = 0;         // T
  torch::Tensor rgb;          // (B, T, S, S, 3) uint8 RGB as stored (not normalized)
  torch::Tensor odometry;     // (B, T, 7) float32; odometry[:, 0] = identity (window start)
  torch::Tensor poses;        // (B, T, 7) float32 absolute world poses (t xyz, q wxyz)
  std::vector<int64_t> episodes;  // (B) global episode indices
  std::vector<int64_t> starts;    // (B) first episode step of each window
  std::vector<QuerySet> queries;  // one per query step, in increasing step order
  std::vector<int64_t> segment_ends;  // (N) e_n = queries[n].step + 1 (data/segment_plan.h)
};

}  // namespace chimera::data
