#include "models/student_memory.h"

#include <sstream>
#include <stdexcept>

namespace chimera::models {

torch::Tensor StudentMemoryImpl::slot_view(const torch::Tensor& memory) const {
  if (shape_.slots == 0) return {};
  return memory.view({memory.size(0), shape_.slots, shape_.slot_dim});
}

int64_t StudentMemoryImpl::check_memory(const torch::Tensor& memory, const char* who) const {
  bool ok = memory.defined() && memory.dim() == static_cast<int64_t>(shape_.state.size()) + 1;
  for (size_t i = 0; ok && i < shape_.state.size(); ++i)
    ok = memory.size(static_cast<int64_t>(i) + 1) == shape_.state[i];
  if (!ok) {
    std::ostringstream os;
    os << who << ": memory must be (B";
    for (int64_t d : shape_.state) os << ", " << d;
    os << "), got " << (memory.defined() ? memory.sizes() : c10::IntArrayRef{});
    TORCH_CHECK(false, os.str());
  }
  return memory.size(0);
}

void StudentMemoryImpl::check_obs(const torch::Tensor& obs_token, int64_t batch, int64_t obs_dim,
                                  const char* who) const {
  TORCH_CHECK(obs_token.dim() == 2 && obs_token.size(0) == batch && obs_token.size(1) == obs_dim, who,
              ": obs_token must be (B=", batch, ", ", obs_dim, "), got ", obs_token.sizes());
}

}  // namespace chimera::models
