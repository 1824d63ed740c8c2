#include "checkpoints/checkpoint_info.h"

#include <yaml-cpp/yaml.h>

#include <cstdio>
#include <sstream>

#include "checkpoints/checkpoint.h"

namespace chimera::checkpoints {

namespace {

// The keys worth a glance; the full text is in the manifest (and in --json).
const char* kSummaryKeys[] = {"model.student.kind", "model.student.slots", "model.student.dim",
                              "model.student.layers", "model.teacher.layers", "model.teacher.dim",
                              "train.batch_size", "train.steps", "train.epochs", "train.seed",
                              "optim.lr", "distill.weight", "distill.segments"};

std::vector<std::pair<std::string, std::string>> summarize(const std::string& config) {
  std::vector<std::pair<std::string, std::string>> out;
  YAML::Node root;
  try {
    root = YAML::Load(config);
  } catch (const YAML::Exception&) {
    return out;
  }
  for (const char* key : kSummaryKeys) {
    YAML::Node node = YAML::Clone(root);
    std::stringstream parts(key);
    std::string part;
    bool found = true;
    while (std::getline(parts, part, '.')) {
      if (!node.IsMap() || !node[part]) {
        found = false;
        break;
      }
      node = node[part];
    }
    if (found && node.IsScalar()) out.emplace_back(key, node.Scalar());
  }
  return out;
}

std::string json_string(const std::string& s) {
  std::string out = "\"";
  for (unsigned char c : s) {
    switch (c) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\n': out += "\\n"; break;
      case '\r': out += "\\r"; break;
      case '\t': out += "\\t"; break;
      default:
        if (c < 0x20) {
          char buf[8];
          std::snprintf(buf, sizeof(buf), "\\u%04x", c);
          out += buf;
        } else {
          out += static_cast<char>(c);
        }
    }
  }
  return out + "\"";
}

}  // namespace

CheckpointInfo CheckpointInfo::inspect(const std::filesystem::path& dir) {
  const Checkpoint ckpt = Checkpoint::open(dir, /*verify=*/false);
  CheckpointInfo info;
  info.dir = dir;
  info.manifest = ckpt.manifest();
  info.problem = ckpt.verify_error();
  info.valid = info.problem.empty();
  for (const auto& m : info.manifest.modules) info.parameters += m.parameters;
  for (const auto& f : info.manifest.files) info.bytes += f.bytes;
  info.config_summary = summarize(info.manifest.config);
  return info;
}

std::string CheckpointInfo::to_text() const {
  std::ostringstream os;
  const Manifest& m = manifest;
  os << "checkpoint: " << dir.string() << "\n";
  os << "valid: " << (valid ? "yes" : "no (" + problem + ")") << "\n";
  os << "format_version: " << m.format_version << "\n";
  os << "step: " << m.step << "\n";
  os << "epoch: " << m.epoch << "\n";
  os << "world_size: " << m.world_size << "\n";
  os << "created: " << m.created << " (chimera " << m.chimera_version << ")\n";
  os << "parameters: " << parameters << "\n";
  for (const auto& mod : m.modules) {
    os << "  module " << mod.name << ": " << mod.parameters << " parameters, " << mod.tensors << " tensors ("
       << mod.buffers.size() << " buffers)\n";
  }
  os << "optimizers:";
  for (const auto& o : m.optimizers) os << " " << o;
  os << "\ntensors:";
  for (const auto& t : m.tensors) os << " " << t;
  os << "\nblobs:";
  for (const auto& b : m.blobs) os << " " << b;
  os << "\nfiles: " << m.files.size() << " (" << bytes << " bytes)\n";
  os << "config_sha256: " << m.config_sha256 << "\n";
  os << "config:";
  if (config_summary.empty()) os << " (no summary keys)";
  os << "\n";
  for (const auto& [key, value] : config_summary) os << "  " << key << ": " << value << "\n";
  return os.str();
}

std::string CheckpointInfo::to_json() const {
  const Manifest& m = manifest;
  std::ostringstream os;
  os << "{\"path\": " << json_string(dir.string()) << ", \"valid\": " << (valid ? "true" : "false")
     << ", \"problem\": " << json_string(problem) << ", \"format_version\": " << m.format_version
     << ", \"step\": " << m.step << ", \"epoch\": " << m.epoch << ", \"world_size\": " << m.world_size
     << ", \"created\": " << json_string(m.created) << ", \"chimera_version\": " << json_string(m.chimera_version)
     << ", \"parameters\": " << parameters << ", \"bytes\": " << bytes << ", \"modules\": [";
  for (size_t i = 0; i < m.modules.size(); ++i) {
    const auto& mod = m.modules[i];
    os << (i ? ", " : "") << "{\"name\": " << json_string(mod.name) << ", \"parameters\": " << mod.parameters
       << ", \"tensors\": " << mod.tensors << "}";
  }
  auto list = [&](const std::vector<std::string>& items) {
    os << "[";
    for (size_t i = 0; i < items.size(); ++i) os << (i ? ", " : "") << json_string(items[i]);
    os << "]";
  };
  os << "], \"optimizers\": ";
  list(m.optimizers);
  os << ", \"tensors\": ";
  list(m.tensors);
  os << ", \"blobs\": ";
  list(m.blobs);
  os << ", \"files\": [";
  for (size_t i = 0; i < m.files.size(); ++i) {
    os << (i ? ", " : "") << "{\"name\": " << json_string(m.files[i].name) << ", \"sha256\": "
       << json_string(m.files[i].sha256) << ", \"bytes\": " << m.files[i].bytes << "}";
  }
  os << "], \"config_summary\": {";
  for (size_t i = 0; i < config_summary.size(); ++i) {
    os << (i ? ", " : "") << json_string(config_summary[i].first) << ": " << json_string(config_summary[i].second);
  }
  os << "}, \"config_sha256\": " << json_string(m.config_sha256) << ", \"config\": " << json_string(m.config) << "}\n";
  return os.str();
}

}  // namespace chimera::checkpoints
