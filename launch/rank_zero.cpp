#include "launch/rank_zero.h"

#include <exception>
#include <string>

#include "launch/world.h"

namespace chimera::launch {

void rank_zero_only(const Communicator& comm, const std::function<void()>& fn) {
  if (comm.rank() == 0) fn();
}

void rank_zero_only(const std::function<void()>& fn) {
  if (World::get().is_rank0()) fn();
}

void rank_zero_checked(Communicator& comm, const std::function<void()>& fn) {
  std::exception_ptr error;
  std::string message;
  if (comm.rank() == 0) {
    try {
      fn();
    } catch (const std::exception& e) {
      error = std::current_exception();
      message = e.what();
    } catch (...) {
      error = std::current_exception();
      message = "unknown error";
    }
    if (error && message.empty()) message = "(error without a message)";
  }
  if (comm.size() > 1) {
    auto options = torch::TensorOptions().dtype(torch::kLong);
    if (comm.device_type() == torch::kCUDA) options = options.device(torch::kCUDA);
    // (1,): length of rank 0's error message, 0 = success; then the message bytes.
    auto length = torch::full({1}, static_cast<int64_t>(message.size()), options);
    comm.broadcast(length, 0, "rank_zero_checked");
    const int64_t n = length.cpu().item<int64_t>();
    if (n > 0) {
      auto bytes = torch::zeros({n}, options.dtype(torch::kByte));
      if (comm.rank() == 0) bytes.copy_(torch::from_blob(message.data(), {n}, torch::kByte));
      comm.broadcast(bytes, 0, "rank_zero_checked message");
      if (comm.rank() != 0) {
        auto host = bytes.cpu();
        throw std::runtime_error("rank 0 failed: " +
                                 std::string(static_cast<const char*>(host.data_ptr()), static_cast<size_t>(n)));
      }
    }
  }
  if (error) std::rethrow_exception(error);
}

}  // namespace chimera::launch
