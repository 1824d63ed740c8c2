#include "checkpoints/tensor_archive.h"

#include <cstring>
#include <sstream>
#include <stdexcept>

namespace chimera::checkpoints {

namespace {
std::string first_line(const std::string& text) { return text.substr(0, text.find('\n')); }
}  // namespace

NamedTensors module_tensors(const torch::nn::Module& module) {
  NamedTensors out;
  for (const auto& item : module.named_parameters(/*recurse=*/true)) out.emplace_back(item.key(), item.value());
  for (const auto& item : module.named_buffers(/*recurse=*/true)) out.emplace_back(item.key(), item.value());
  return out;
}

std::string archive_to_bytes(torch::serialize::OutputArchive& archive) {
  std::ostringstream os;
  archive.save_to(os);
  return os.str();
}

void load_archive(const std::filesystem::path& path, torch::serialize::InputArchive& archive,
                  const c10::optional<torch::Device>& device) {
  try {
    archive.load_from(path.string(), device);
  } catch (const c10::Error& e) {
    throw std::invalid_argument(path.string() + ": not a readable LibTorch archive (" +
                                first_line(e.what_without_backtrace()) + ")");
  }
}

void load_archive_bytes(const std::string& bytes, const std::string& where,
                        torch::serialize::InputArchive& archive) {
  try {
    archive.load_from(bytes.data(), bytes.size(), torch::kCPU);
  } catch (const c10::Error& e) {
    throw std::invalid_argument(where + ": not a readable LibTorch archive (" +
                                first_line(e.what_without_backtrace()) + ")");
  }
}

NamedTensors read_all(torch::serialize::InputArchive& archive, const std::string& where) {
  NamedTensors out;
  try {
    for (const auto& key : archive.keys()) {
      torch::Tensor t;
      if (!archive.try_read(key, t)) throw std::invalid_argument(where + ": entry '" + key + "' is not a tensor");
      out.emplace_back(key, t);
    }
  } catch (const c10::Error& e) {
    throw std::invalid_argument(where + ": cannot read entries (" + first_line(e.what_without_backtrace()) + ")");
  }
  return out;
}

torch::Tensor blob_to_tensor(const std::string& bytes) {
  auto t = torch::empty({static_cast<int64_t>(bytes.size())}, torch::kUInt8);
  if (!bytes.empty()) std::memcpy(t.data_ptr(), bytes.data(), bytes.size());
  return t;
}

std::string tensor_to_blob(const torch::Tensor& tensor) {
  auto t = tensor.to(torch::kCPU).contiguous();
  TORCH_CHECK(t.scalar_type() == torch::kUInt8, "blob tensor must be uint8");
  return std::string(static_cast<const char*>(t.data_ptr()), static_cast<size_t>(t.numel()));
}

std::string shape_string(const torch::Tensor& tensor) {
  std::ostringstream os;
  os << "[";
  for (int64_t i = 0; i < tensor.dim(); ++i) os << (i ? ", " : "") << tensor.size(i);
  os << "]";
  return os.str();
}

}  // namespace chimera::checkpoints
