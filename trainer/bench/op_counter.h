#pragma once
// Counts ATen operator calls while it lives, on every thread (the autograd engine's included),
// through a global RecordFunction callback (scopes FUNCTION and BACKWARD_FUNCTION). What the
// benchmarks report per training step to expose host/launch overhead: on CUDA each op that
// runs a kernel costs ~5-10 us of host time whatever its size, and a sync op makes the host
// wait for the GPU. The counts are the same on CPU and CUDA (a CUDA-only fused kernel aside),
// so they can be measured on a machine without a GPU.
//
//   OpCounter counter;                      // one at a time
//   forward();  const OpCounts f = counter.counts();
//   backward(); const OpCounts b = counter.counts() - f;
//
// Counting slows the ops down (a mutex per call): count a separate, untimed step.
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace chimera::bench {

struct OpCounts {
  int64_t ops = 0;        // operator calls through the dispatcher, at any nesting depth
  int64_t top_level = 0;  // ... not nested in another op: the calls our code (or autograd) makes
  int64_t leaf = 0;       // ... with no op nested inside: kernels, views and metadata ops
  int64_t kernels = 0;    // ops other than views and allocations (is_metadata_op) with no such
                          // op nested inside: on CUDA about the kernels launched (aten::linear
                          // shows as its addmm, a copying reshape() as its copy_)
  int64_t in_backward = 0;     // ops run inside an autograd node (part of `ops`)
  int64_t backward_nodes = 0;  // autograd node applications (AccumulateGrad included)
  // Calls of ops that make the host wait for the device on CUDA (aten::item, _local_scalar_dense,
  // nonzero, is_nonzero, masked_select, equal, unique*, repeat_interleave), outermost only: an
  // item() that calls _local_scalar_dense counts once. Host<->device copies (.cpu()) are not
  // visible here (on CPU they are no ops at all). The items the CPU kernel of
  // at::_fused_adamw_ runs on its step counts are not counted (on CUDA the kernel reads them).
  int64_t syncs = 0;
  std::map<std::string, int64_t> sync_ops;   // syncs by (outermost) op name
  std::map<std::string, int64_t> top_names;  // top_level by op name
  std::map<std::string, int64_t> kernel_names;  // kernels by op name

  OpCounts operator-(const OpCounts& earlier) const;
  // "aten::item x2, aten::nonzero x1" (empty when none).
  std::string sync_summary() const;
  // The n most frequent top-level ops, "aten::linear x120, aten::add x80, ...".
  std::string top_summary(size_t n) const;
  // The n most frequent kernel ops, "aten::addmm x96, aten::layer_norm x68, ...".
  std::string kernel_summary(size_t n) const;
};

// Whether a call of the operator `name` ("aten::item") waits for the device on CUDA.
bool is_sync_op(const std::string& name);
// Whether `name` ("aten::view") only makes a view or an allocation, with no kernel of its own.
bool is_metadata_op(const std::string& name);

class OpCounter {
 public:
  OpCounter();   // starts counting (throws if another OpCounter is alive)
  ~OpCounter();  // stops
  OpCounter(const OpCounter&) = delete;
  OpCounter& operator=(const OpCounter&) = delete;

  // What was counted since construction.
  OpCounts counts() const;
};

}  // namespace chimera::bench
