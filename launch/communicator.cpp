#include "launch/communicator.h"

#include <sstream>

namespace chimera::launch {

std::string to_string(ReduceOp op) {
  switch (op) {
    case ReduceOp::kSum: return "sum";
    case ReduceOp::kAvg: return "avg";
    case ReduceOp::kMax: return "max";
    case ReduceOp::kMin: return "min";
  }
  return "?";
}

std::string describe_collective(const std::string& name, uint64_t seq, const torch::Tensor& tensor,
                                const std::string& extra, const std::string& tag) {
  std::ostringstream os;
  os << name << " #" << seq;
  if (!extra.empty()) os << " " << extra;
  if (tensor.defined()) os << " " << c10::toString(tensor.scalar_type()) << tensor.sizes();
  if (!tag.empty()) os << " (" << tag << ")";
  return os.str();
}

}  // namespace chimera::launch
