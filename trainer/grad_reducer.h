#pragma once
// Data-parallel gradient averaging with communication overlapped with
// backward: PyTorch DDP's reducer, in C++ (DESIGN.md §7).
//
// Parameters are grouped into flat buckets (grad_buckets.h). A hook on each
// parameter's gradient accumulator fires when backward has produced its
// gradient; the hook copies it into its bucket (unless .grad() already is its
// bucket view, see below), and a full bucket is scaled by grad_scale (1/world:
// the average) and all-reduced (sum) at once, while backward goes on computing
// earlier layers. Buckets launch strictly in bucket order, so every rank issues
// the same collectives in the same order. finalize() fills the parameters that
// got no gradient this step with their existing gradient or zeros (an unused
// parameter never deadlocks), waits for every bucket and makes each .grad() a
// view of its averaged bucket (PyTorch DDP's gradient_as_bucket_view: no copy
// back; clip_grad_norm scales a few buckets, not every parameter). The view
// stays bound until optimizer.zero_grad(set_to_none=true) drops it; after
// reducer.zero_grad() (or set_to_none=false) autograd accumulates straight into
// the bucket and the hook copies nothing.
//
// Per step:
//   for each micro-batch but the last:  { auto guard = reducer.no_sync(); loss.backward(); }
//   loss.backward();                      // buckets all-reduce during this one
//   reducer.finalize();                   // gradients now averaged, identical on every rank
//   torch::Tensor norm = reducer.clip_grad_norm(max_norm);  // global norm, before clipping
//   optimizer.step(); reducer.zero_grad();   // or optimizer.zero_grad()
//
// Construct after the model is on its device (hooks bind to those tensors),
// then call broadcast_parameters() once so every rank starts from rank 0's
// weights. The model must not change its parameter list afterwards.
#include <torch/torch.h>

#include <atomic>
#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "launch/communicator.h"
#include "trainer/config/distributed_config.h"
#include "trainer/grad_buckets.h"

namespace chimera::trainer {

struct GradReducerOptions {
  double bucket_mb = 25;       // distributed.bucket_mb
  double first_bucket_mb = 1;  // distributed.first_bucket_mb
  static GradReducerOptions from_config(const config::DistributedConfig& config);
};

struct GradReducerStats {
  int64_t step = -1;                 // the finalize() these numbers belong to (0-based)
  double exposed_ms = 0;             // all-reduce time not hidden behind backward (see stats())
  int64_t buckets = 0;
  int64_t buckets_launched_in_backward = 0;  // the rest were launched by finalize()
  int64_t unused_parameters = 0;     // got no gradient from backward this step
  int64_t bytes = 0;                 // all-reduced per step
};

using NamedTensors = std::vector<std::pair<std::string, torch::Tensor>>;

class GradReducer {
 public:
  // Every parameter of `module` that requires grad, and its buffers.
  GradReducer(torch::nn::Module& module, launch::CommunicatorPtr comm, GradReducerOptions options = {});
  GradReducer(NamedTensors parameters, NamedTensors buffers, launch::CommunicatorPtr comm,
              GradReducerOptions options = {});
  ~GradReducer();
  GradReducer(const GradReducer&) = delete;
  GradReducer& operator=(const GradReducer&) = delete;

  // Collective. Checks that every rank has the same parameters and buffers
  // (names in order, shapes, dtypes) and throws on every rank otherwise,
  // naming the first mismatching tensor and rank; then copies root's values.
  void broadcast_parameters(int root = 0);
  void broadcast_buffers(int root = 0);

  // While on, backward passes only accumulate into .grad() (gradient
  // accumulation); the next synchronized backward reduces the sum.
  class NoSyncGuard {
   public:
    explicit NoSyncGuard(GradReducer& reducer);
    ~NoSyncGuard();
    NoSyncGuard(const NoSyncGuard&) = delete;
    NoSyncGuard& operator=(const NoSyncGuard&) = delete;

   private:
    GradReducer& reducer_;
    bool previous_;
  };
  NoSyncGuard no_sync() { return NoSyncGuard(*this); }
  void set_no_sync(bool on);
  bool no_sync_enabled() const;

  // Factor applied to local gradients as they enter the buckets; the buckets
  // are then summed. Default 1/world (the average of equal shards). With
  // uneven shards and a per-rank mean loss, use local_count / global_count so
  // the result is the gradient of the global mean. Applies from the next step.
  void set_grad_scale(double scale);
  double grad_scale() const;

  // Waits for every bucket; .grad() of every parameter then holds the reduced
  // gradient (defined even for parameters that got none). Call once per step,
  // after the last backward, outside no_sync.
  void finalize();

  // Global L2 norm of the reduced gradients (all parameters), before clipping, as a 0-dim
  // float32 tensor on the gradients' device; scales the gradients by
  // min(1, max_norm / (norm + 1e-6)) as torch.nn.utils.clip_grad_norm_ does (max_norm <= 0:
  // measure only). All on the device, no host synchronisation: read the norm when it is
  // needed. A non-finite norm makes the gradients non-finite too (the loop skips that step).
  // Call after finalize(); no communication needed.
  torch::Tensor clip_grad_norm(double max_norm);

  // Zeros the gradients for the next step: the buckets (one op each) with every .grad() bound
  // to its bucket, so autograd accumulates straight into them. What optimizer.zero_grad()
  // does, without an op per parameter. Not inside a step (between backward and finalize()).
  void zero_grad();

  // CPU: measured in finalize() on the host. CUDA: the time the compute
  // stream idled waiting for the all-reduces, known once the GPU got there,
  // so it may belong to an earlier step (see step).
  GradReducerStats stats();

  // Observability (tests, benchmarks).
  const std::vector<GradBucket>& buckets() const;
  int64_t buckets_launched() const;     // in the current step so far
  bool bucket_started(size_t bucket) const;  // its all-reduce is running or done
  const std::vector<std::string>& parameter_names() const;

  struct State;  // implementation; shared with the autograd hooks (which outlive nothing: weak refs)

 private:
  std::shared_ptr<State> state_;
};

}  // namespace chimera::trainer
