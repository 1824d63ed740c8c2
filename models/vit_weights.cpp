#include "models/vit_weights.h"

#include <torch/serialize.h>

#include <fstream>
#include <iterator>
#include <set>
#include <sstream>
#include <stdexcept>

#include "models/vit.h"

namespace chimera::models {

namespace {
std::string shape_str(const torch::Tensor& t) {
  std::ostringstream os;
  os << t.sizes();
  return os.str();
}
}  // namespace

StateDict read_state_dict(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot open state dict '" + path + "'");
  std::vector<char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  torch::IValue value;
  try {
    value = torch::pickle_load(bytes);
  } catch (const std::exception& e) {
    throw std::runtime_error("state dict '" + path + "' is not a torch.save file: " + e.what());
  }
  if (!value.isGenericDict()) {
    throw std::runtime_error("state dict '" + path + "' holds a " + value.tagKind() +
                             ", expected a dict {str: Tensor} (save dict(model.state_dict()), not an "
                             "OrderedDict or a module)");
  }
  StateDict out;
  for (const auto& item : value.toGenericDict()) {
    if (!item.key().isString()) throw std::runtime_error("state dict '" + path + "' has a non-string key");
    const std::string key = item.key().toStringRef();
    if (!item.value().isTensor()) {
      throw std::runtime_error("state dict '" + path + "': key '" + key + "' holds a " +
                               item.value().tagKind() + ", not a Tensor");
    }
    out[key] = item.value().toTensor();
  }
  return out;
}

void write_state_dict(const StateDict& dict, const std::string& path) {
  c10::Dict<std::string, torch::Tensor> d;
  for (const auto& [key, tensor] : dict) d.insert(key, tensor.detach().cpu().contiguous());
  const std::vector<char> bytes = torch::pickle_save(torch::IValue(d));
  std::ofstream out(path, std::ios::binary);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (!out) throw std::runtime_error("cannot write state dict '" + path + "'");
}

StateDict module_state_dict(const torch::nn::Module& module) {
  StateDict out;
  for (const auto& item : module.named_parameters(/*recurse=*/true)) out[item.key()] = item.value();
  for (const auto& item : module.named_buffers(/*recurse=*/true)) out[item.key()] = item.value();
  return out;
}

void load_state_dict(torch::nn::Module& module, const StateDict& dict, const std::string& source,
                     const std::vector<std::string>& ignore) {
  const std::set<std::string> ignored(ignore.begin(), ignore.end());
  StateDict own = module_state_dict(module);
  std::vector<std::string> missing, unexpected, mismatched;
  for (const auto& [key, tensor] : own) {
    auto it = dict.find(key);
    if (it == dict.end()) {
      missing.push_back(key);
    } else if (it->second.sizes() != tensor.sizes()) {
      mismatched.push_back(key + " (file " + shape_str(it->second) + ", model " + shape_str(tensor) + ")");
    }
  }
  for (const auto& [key, tensor] : dict) {
    if (!own.count(key) && !ignored.count(key)) unexpected.push_back(key);
  }
  if (!missing.empty() || !unexpected.empty() || !mismatched.empty()) {
    std::ostringstream os;
    os << "state dict '" << source << "' does not match the model:";
    auto list = [&os](const char* what, const std::vector<std::string>& keys) {
      if (keys.empty()) return;
      os << " " << what << " keys:";
      for (size_t i = 0; i < keys.size(); ++i) os << (i ? ", " : " ") << keys[i];
      os << ";";
    };
    list("missing", missing);
    list("unexpected", unexpected);
    list("mis-shaped", mismatched);
    throw std::runtime_error(os.str());
  }
  torch::NoGradGuard no_grad;
  for (auto& [key, tensor] : own) {
    const torch::Tensor& src = dict.at(key);
    tensor.copy_(src.to(tensor.device(), tensor.scalar_type()));
  }
}

void load_vit_weights(ViTImpl& vit, const std::string& path) {
  std::vector<std::string> ignore;
  if (!vit.mask_token_.defined()) ignore.push_back("mask_token");
  load_state_dict(vit, read_state_dict(path), path, ignore);
}

}  // namespace chimera::models
