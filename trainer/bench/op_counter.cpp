#include "trainer/bench/op_counter.h"

#include <ATen/record_function.h>
#include <c10/util/Exception.h>

#include <algorithm>
#include <atomic>
#include <cstring>
#include <mutex>
#include <sstream>
#include <unordered_set>

namespace chimera::bench {
namespace {

struct State {
  uint64_t generation = 0;
  std::atomic<int64_t> ops{0}, top_level{0}, leaf{0}, kernels{0}, in_backward{0}, backward_nodes{0}, syncs{0};
  std::mutex mutex;
  std::map<std::string, int64_t> sync_ops, top_names, kernel_names;
};

// The live counter's state (null when none); generations tell apart records begun under an
// earlier counter.
std::atomic<State*> g_state{nullptr};
std::atomic<uint64_t> g_generation{0};

// One open record on this thread.
struct Frame {
  bool backward = false;  // an autograd node, else an op
  bool has_child = false;
  bool kernel_below = false;  // a kernel op (see OpCounts::kernels) ran nested in this one
  bool sync = false;  // this op or an enclosing one is a sync op
  bool host_read = false;  // ... or an op listed by reads_scalars_on_cpu
  uint64_t generation = 0;
};
thread_local std::vector<Frame> t_stack;
thread_local int64_t t_op_depth = 0;
thread_local int64_t t_backward_depth = 0;

// Ops whose CPU kernel reads device scalars with item() where the CUDA kernel reads them on
// the device (at::_fused_adamw_'s step counts): their nested items are no syncs on a GPU.
bool reads_scalars_on_cpu(const char* name) {
  return std::strcmp(name, "aten::_fused_adamw_") == 0 || std::strcmp(name, "aten::_fused_adam_") == 0;
}

std::unique_ptr<at::ObserverContext> on_start(const at::RecordFunction& fn) {
  State* state = g_state.load(std::memory_order_acquire);
  Frame frame;
  frame.backward = fn.scope() == at::RecordScope::BACKWARD_FUNCTION;
  frame.generation = state ? state->generation : 0;
  const bool enclosing_sync = !t_stack.empty() && t_stack.back().sync;
  if (!t_stack.empty()) t_stack.back().has_child = true;
  if (frame.backward) {
    frame.sync = enclosing_sync;
    if (state) ++state->backward_nodes;
    ++t_backward_depth;
  } else {
    const char* name = fn.name();
    // Inside an op whose CPU kernel reads scalars with item() (reads_scalars_on_cpu), nothing syncs.
    const bool host_read = !t_stack.empty() && t_stack.back().host_read;
    const bool sync = !host_read && is_sync_op(name);
    frame.sync = enclosing_sync || sync;
    frame.host_read = host_read || reads_scalars_on_cpu(name);
    if (state) {
      ++state->ops;
      if (t_backward_depth > 0) ++state->in_backward;
      if (t_op_depth == 0) {
        ++state->top_level;
        std::lock_guard<std::mutex> lock(state->mutex);
        ++state->top_names[name];
      }
      if (sync && !enclosing_sync) {
        ++state->syncs;
        std::lock_guard<std::mutex> lock(state->mutex);
        ++state->sync_ops[name];
      }
    }
    ++t_op_depth;
  }
  t_stack.push_back(frame);
  return nullptr;
}

void on_end(const at::RecordFunction& fn, at::ObserverContext* /*context*/) {
  if (t_stack.empty()) return;  // begun before this thread's first counted record
  const Frame frame = t_stack.back();
  t_stack.pop_back();
  if (frame.backward) {
    --t_backward_depth;
    if (frame.kernel_below && !t_stack.empty()) t_stack.back().kernel_below = true;
    return;
  }
  --t_op_depth;
  // The innermost op that is not a view or allocation is the one that runs a kernel.
  const char* name = fn.name();
  const bool kernel = !frame.kernel_below && !is_metadata_op(name);
  if (!t_stack.empty() && (kernel || frame.kernel_below)) t_stack.back().kernel_below = true;
  State* state = g_state.load(std::memory_order_acquire);
  if (!state || frame.generation != state->generation) return;
  if (!frame.has_child) ++state->leaf;
  if (!kernel) return;
  ++state->kernels;
  std::lock_guard<std::mutex> lock(state->mutex);
  ++state->kernel_names[name];
}

at::CallbackHandle g_handle = 0;

}  // namespace

bool is_sync_op(const std::string& name) {
  static const std::unordered_set<std::string> kSync = {
      "aten::item",         "aten::_local_scalar_dense", "aten::nonzero",   "aten::is_nonzero",
      "aten::masked_select", "aten::equal",              "aten::_unique2",  "aten::unique_dim",
      "aten::unique_consecutive", "aten::repeat_interleave"};
  return kSync.count(name) > 0;
}

bool is_metadata_op(const std::string& name) {
  // Views, reshapes and allocations: no kernel of their own (an empty tensor is not filled).
  static const std::unordered_set<std::string> kMetadata = {
      "aten::view",          "aten::_unsafe_view",  "aten::reshape",     "aten::_reshape_alias",
      "aten::as_strided",    "aten::t",             "aten::transpose",   "aten::permute",
      "aten::unsqueeze",     "aten::squeeze",       "aten::expand",      "aten::slice",
      "aten::select",        "aten::narrow",        "aten::split",       "aten::split_with_sizes",
      "aten::chunk",         "aten::unbind",        "aten::alias",       "aten::detach",
      "aten::empty",         "aten::empty_strided", "aten::empty_like",  "aten::view_as",
      "aten::flatten",       "aten::unflatten",     "aten::lift_fresh",  "aten::resolve_conj",
      "aten::resolve_neg",   "aten::set_",          "aten::resize_",     "aten::_nested_tensor_from_mask_left_aligned",
      "aten::expand_as",     "aten::contiguous",    "aten::to",          "aten::movedim",
      "aten::result_type",   "aten::is_same_size",  "aten::size",        "aten::stride"};
  return kMetadata.count(name) > 0;
}

OpCounts OpCounts::operator-(const OpCounts& earlier) const {
  OpCounts d = *this;
  d.ops -= earlier.ops;
  d.top_level -= earlier.top_level;
  d.leaf -= earlier.leaf;
  d.kernels -= earlier.kernels;
  d.in_backward -= earlier.in_backward;
  d.backward_nodes -= earlier.backward_nodes;
  d.syncs -= earlier.syncs;
  for (const auto& [name, n] : earlier.sync_ops) d.sync_ops[name] -= n;
  for (const auto& [name, n] : earlier.top_names) d.top_names[name] -= n;
  for (const auto& [name, n] : earlier.kernel_names) d.kernel_names[name] -= n;
  for (auto* map : {&d.sync_ops, &d.top_names, &d.kernel_names}) {
    for (auto it = map->begin(); it != map->end();) it = it->second == 0 ? map->erase(it) : std::next(it);
  }
  return d;
}

namespace {
std::string summary(const std::map<std::string, int64_t>& counts, size_t n) {
  std::vector<std::pair<std::string, int64_t>> sorted(counts.begin(), counts.end());
  std::stable_sort(sorted.begin(), sorted.end(), [](const auto& a, const auto& b) { return a.second > b.second; });
  std::ostringstream os;
  for (size_t i = 0; i < std::min(n, sorted.size()); ++i) {
    os << (i ? ", " : "") << sorted[i].first << " x" << sorted[i].second;
  }
  return os.str();
}
}  // namespace

std::string OpCounts::sync_summary() const { return summary(sync_ops, sync_ops.size()); }
std::string OpCounts::top_summary(size_t n) const { return summary(top_names, n); }
std::string OpCounts::kernel_summary(size_t n) const { return summary(kernel_names, n); }

OpCounter::OpCounter() {
  auto* state = new State();
  state->generation = ++g_generation;
  State* expected = nullptr;
  if (!g_state.compare_exchange_strong(expected, state)) {
    delete state;
    TORCH_CHECK(false, "OpCounter: another OpCounter is counting");
  }
  g_handle = at::addGlobalCallback(at::RecordFunctionCallback(&on_start, &on_end)
                                       .needsInputs(false)
                                       .scopes({at::RecordScope::FUNCTION, at::RecordScope::BACKWARD_FUNCTION}));
}

OpCounter::~OpCounter() {
  at::removeCallback(g_handle);
  // Records still open on other threads may end after this: on_end then sees null (or a newer
  // counter's generation) and counts nothing. The state is leaked on purpose for that reason:
  // a few hundred bytes per counter, and benchmarks make a handful.
  g_state.store(nullptr, std::memory_order_release);
}

OpCounts OpCounter::counts() const {
  State* state = g_state.load(std::memory_order_acquire);
  OpCounts c;
  if (!state) return c;
  c.ops = state->ops;
  c.top_level = state->top_level;
  c.leaf = state->leaf;
  c.kernels = state->kernels;
  c.in_backward = state->in_backward;
  c.backward_nodes = state->backward_nodes;
  c.syncs = state->syncs;
  std::lock_guard<std::mutex> lock(state->mutex);
  c.sync_ops = state->sync_ops;
  c.top_names = state->top_names;
  c.kernel_names = state->kernel_names;
  return c;
}

}  // namespace chimera::bench
