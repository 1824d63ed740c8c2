#pragma once
// Thin helpers over LibTorch's serialize archives. Every archive we write is
// flat: one entry per tensor, keyed by its dotted module path
// ("blocks.0.attn.qkv.weight"), so that the CLI can list, compare and export a
// checkpoint without knowing the model. Blobs (raw bytes) are stored as uint8 tensors.
#include <torch/torch.h>

#include <filesystem>
#include <string>
#include <utility>
#include <vector>

namespace chimera::checkpoints {

using NamedTensors = std::vector<std::pair<std::string, torch::Tensor>>;

// Parameters then buffers of `module` (recursive, dotted names), in registration order.
NamedTensors module_tensors(const torch::nn::Module& module);

// The archive's serialized bytes (LibTorch's zip format, readable by torch.jit.load).
std::string archive_to_bytes(torch::serialize::OutputArchive& archive);

// Reads an archive file, mapping tensors to `device`; a parse failure throws
// std::invalid_argument naming the file.
void load_archive(const std::filesystem::path& path, torch::serialize::InputArchive& archive,
                  const c10::optional<torch::Device>& device = torch::kCPU);
void load_archive_bytes(const std::string& bytes, const std::string& where,
                        torch::serialize::InputArchive& archive);

// Every entry of a flat archive, in key order; throws std::invalid_argument naming `where`.
NamedTensors read_all(torch::serialize::InputArchive& archive, const std::string& where);

torch::Tensor blob_to_tensor(const std::string& bytes);
std::string tensor_to_blob(const torch::Tensor& tensor);

// "[4, 3]".
std::string shape_string(const torch::Tensor& tensor);

}  // namespace chimera::checkpoints
