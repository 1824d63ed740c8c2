#include "checkpoints/manifest.h"

#include <yaml-cpp/yaml.h>

#include <cstdio>
#include <stdexcept>

namespace chimera::checkpoints {

std::string Manifest::rank_file(int rank) {
  char name[32];
  std::snprintf(name, sizeof(name), "rank-%05d.pt", rank);
  return name;
}

const Manifest::File* Manifest::find_file(const std::string& name) const {
  for (const auto& f : files) {
    if (f.name == name) return &f;
  }
  return nullptr;
}

const Manifest::Module* Manifest::find_module(const std::string& name) const {
  for (const auto& m : modules) {
    if (m.name == name) return &m;
  }
  return nullptr;
}

namespace {

bool literal_round_trips(const std::string& text) {
  YAML::Emitter probe;
  // Followed by another key, as in the manifest, so that the block's end is not the document's end.
  probe << YAML::BeginMap << YAML::Key << "k" << YAML::Value << YAML::Literal << text;
  probe << YAML::Key << "z" << YAML::Value << 0 << YAML::EndMap;
  if (!probe.good()) return false;
  try {
    return YAML::Load(std::string(probe.c_str()) + "\n")["k"].as<std::string>() == text;
  } catch (const YAML::Exception&) {
    return false;
  }
}

}  // namespace

std::string Manifest::to_yaml() const {
  YAML::Emitter out;
  out << YAML::BeginMap;
  out << YAML::Key << "format" << YAML::Value << kFormatName;
  out << YAML::Key << "format_version" << YAML::Value << format_version;
  out << YAML::Key << "step" << YAML::Value << step;
  out << YAML::Key << "epoch" << YAML::Value << epoch;
  out << YAML::Key << "world_size" << YAML::Value << world_size;
  out << YAML::Key << "created" << YAML::Value << created;
  out << YAML::Key << "chimera_version" << YAML::Value << chimera_version;
  out << YAML::Key << "modules" << YAML::Value << YAML::BeginSeq;
  for (const auto& m : modules) {
    out << YAML::BeginMap << YAML::Key << "name" << YAML::Value << m.name;
    out << YAML::Key << "file" << YAML::Value << module_file(m.name);
    out << YAML::Key << "tensors" << YAML::Value << m.tensors;
    out << YAML::Key << "parameters" << YAML::Value << m.parameters;
    out << YAML::Key << "buffers" << YAML::Value << YAML::Flow << m.buffers << YAML::EndMap;
  }
  out << YAML::EndSeq;
  out << YAML::Key << "optimizers" << YAML::Value << YAML::Flow << optimizers;
  out << YAML::Key << "tensors" << YAML::Value << YAML::Flow << tensors;
  out << YAML::Key << "blobs" << YAML::Value << YAML::Flow << blobs;
  out << YAML::Key << "ranks" << YAML::Value << YAML::BeginSeq;
  for (const auto& r : ranks) {
    out << YAML::BeginMap << YAML::Key << "rank" << YAML::Value << r.rank;
    out << YAML::Key << "file" << YAML::Value << rank_file(r.rank);
    out << YAML::Key << "cpu_rng" << YAML::Value << r.cpu_rng;
    out << YAML::Key << "cuda_rng" << YAML::Value << r.cuda_rng << YAML::EndMap;
  }
  out << YAML::EndSeq;
  out << YAML::Key << "files" << YAML::Value << YAML::BeginSeq;
  for (const auto& f : files) {
    out << YAML::Flow << YAML::BeginMap << YAML::Key << "name" << YAML::Value << f.name;
    out << YAML::Key << "sha256" << YAML::Value << f.sha256;
    out << YAML::Key << "bytes" << YAML::Value << f.bytes << YAML::EndMap;
  }
  out << YAML::EndSeq;
  out << YAML::Key << "config_sha256" << YAML::Value << config_sha256;
  // A literal block keeps the config readable; YAML cannot represent every text
  // that way (e.g. no final newline, trailing blanks), and a changed text would
  // fail config_sha256 at load, so fall back to a quoted scalar when needed.
  out << YAML::Key << "config" << YAML::Value << (literal_round_trips(config) ? YAML::Literal : YAML::DoubleQuoted)
      << config;
  out << YAML::EndMap;
  if (!out.good()) throw std::runtime_error("manifest: YAML emitter error: " + out.GetLastError());
  return std::string(out.c_str()) + "\n";
}

namespace {

template <class T>
T get(const YAML::Node& node, const std::string& key, const std::string& where) {
  const YAML::Node value = node[key];
  if (!value) throw std::invalid_argument(where + ": manifest key '" + key + "' is missing");
  try {
    return value.as<T>();
  } catch (const YAML::Exception& e) {
    throw std::invalid_argument(where + ": manifest key '" + key + "' has the wrong type");
  }
}

template <class T>
std::vector<T> get_list(const YAML::Node& node, const std::string& key, const std::string& where) {
  const YAML::Node value = node[key];
  if (!value) return {};
  if (!value.IsSequence()) throw std::invalid_argument(where + ": manifest key '" + key + "' must be a list");
  return get<std::vector<T>>(node, key, where);
}

}  // namespace

Manifest Manifest::from_yaml(const std::string& text, const std::string& where) {
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw std::invalid_argument(where + ": manifest is not valid YAML (" + std::string(e.what()) + ")");
  }
  if (!root.IsMap()) throw std::invalid_argument(where + ": manifest is not a YAML mapping");
  if (get<std::string>(root, "format", where) != kFormatName) {
    throw std::invalid_argument(where + ": not a Chimera checkpoint manifest (format != " + kFormatName + ")");
  }
  Manifest m;
  m.format_version = get<int>(root, "format_version", where);
  if (m.format_version > kFormatVersion || m.format_version < 1) {
    throw std::invalid_argument(where + ": checkpoint format_version " + std::to_string(m.format_version) +
                                " is not supported (this build reads 1.." + std::to_string(kFormatVersion) + ")");
  }
  m.step = get<int64_t>(root, "step", where);
  m.epoch = get<int64_t>(root, "epoch", where);
  m.world_size = get<int>(root, "world_size", where);
  if (m.world_size < 1) throw std::invalid_argument(where + ": manifest world_size must be >= 1");
  m.created = get<std::string>(root, "created", where);
  m.chimera_version = get<std::string>(root, "chimera_version", where);
  m.config = root["config"] ? get<std::string>(root, "config", where) : "";
  m.config_sha256 = get<std::string>(root, "config_sha256", where);
  for (const auto& node : root["modules"]) {
    Module mod;
    mod.name = get<std::string>(node, "name", where);
    mod.tensors = get<int64_t>(node, "tensors", where);
    mod.parameters = get<int64_t>(node, "parameters", where);
    mod.buffers = get_list<std::string>(node, "buffers", where);
    m.modules.push_back(std::move(mod));
  }
  m.optimizers = get_list<std::string>(root, "optimizers", where);
  m.tensors = get_list<std::string>(root, "tensors", where);
  m.blobs = get_list<std::string>(root, "blobs", where);
  for (const auto& node : root["ranks"]) {
    Rank r;
    r.rank = get<int>(node, "rank", where);
    r.cpu_rng = get<std::string>(node, "cpu_rng", where);
    r.cuda_rng = get_list<std::string>(node, "cuda_rng", where);
    m.ranks.push_back(std::move(r));
  }
  for (const auto& node : root["files"]) {
    File f;
    f.name = get<std::string>(node, "name", where);
    f.sha256 = get<std::string>(node, "sha256", where);
    f.bytes = get<int64_t>(node, "bytes", where);
    m.files.push_back(std::move(f));
  }
  if (static_cast<int>(m.ranks.size()) != m.world_size) {
    throw std::invalid_argument(where + ": manifest lists " + std::to_string(m.ranks.size()) +
                                " ranks for world_size " + std::to_string(m.world_size));
  }
  return m;
}

namespace {
const char* kAlphabet = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
}

std::string base64_encode(const std::string& bytes) {
  std::string out;
  out.reserve((bytes.size() + 2) / 3 * 4);
  size_t i = 0;
  for (; i + 2 < bytes.size(); i += 3) {
    uint32_t v = (uint8_t(bytes[i]) << 16) | (uint8_t(bytes[i + 1]) << 8) | uint8_t(bytes[i + 2]);
    out += kAlphabet[(v >> 18) & 63];
    out += kAlphabet[(v >> 12) & 63];
    out += kAlphabet[(v >> 6) & 63];
    out += kAlphabet[v & 63];
  }
  if (i < bytes.size()) {
    uint32_t v = uint8_t(bytes[i]) << 16;
    if (i + 1 < bytes.size()) v |= uint8_t(bytes[i + 1]) << 8;
    out += kAlphabet[(v >> 18) & 63];
    out += kAlphabet[(v >> 12) & 63];
    out += (i + 1 < bytes.size()) ? kAlphabet[(v >> 6) & 63] : '=';
    out += '=';
  }
  return out;
}

std::string base64_decode(const std::string& text) {
  auto value = [](char c) -> int {
    if (c >= 'A' && c <= 'Z') return c - 'A';
    if (c >= 'a' && c <= 'z') return c - 'a' + 26;
    if (c >= '0' && c <= '9') return c - '0' + 52;
    if (c == '+') return 62;
    if (c == '/') return 63;
    return -1;
  };
  if (text.size() % 4 != 0) throw std::invalid_argument("base64: length is not a multiple of 4");
  std::string out;
  for (size_t i = 0; i < text.size(); i += 4) {
    int v[4];
    for (int k = 0; k < 4; ++k) {
      v[k] = text[i + k] == '=' ? 0 : value(text[i + k]);
      if (v[k] < 0) throw std::invalid_argument("base64: invalid character");
    }
    uint32_t w = (v[0] << 18) | (v[1] << 12) | (v[2] << 6) | v[3];
    out += char((w >> 16) & 255);
    if (text[i + 2] != '=') out += char((w >> 8) & 255);
    if (text[i + 3] != '=') out += char(w & 255);
  }
  return out;
}

}  // namespace chimera::checkpoints
