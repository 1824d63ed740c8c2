#include "trainer/config/config.h"
#include "trainer/config/config_diff.h"

#include "data/segment_plan.h"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <set>
#include <sstream>
#include <type_traits>

namespace chimera::config {
namespace {

// --- type names and conversions ----------------------------------------------

template <class T>
struct TypeName;
template <> struct TypeName<bool> { static constexpr const char* value = "bool"; };
template <> struct TypeName<int64_t> { static constexpr const char* value = "integer"; };
template <> struct TypeName<double> { static constexpr const char* value = "number"; };
template <> struct TypeName<std::string> { static constexpr const char* value = "string"; };
template <> struct TypeName<std::vector<std::string>> { static constexpr const char* value = "list of strings"; };
template <> struct TypeName<std::vector<int64_t>> { static constexpr const char* value = "list of integers"; };

size_t edit_distance(const std::string& a, const std::string& b) {
  std::vector<size_t> row(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    size_t diagonal = row[0];
    row[0] = i;
    for (size_t j = 1; j <= b.size(); ++j) {
      const size_t above = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diagonal = above;
    }
  }
  return row[b.size()];
}

std::string join_path(const std::string& prefix, const std::string& name) {
  return prefix.empty() ? name : prefix + "." + name;
}

// Where a YAML node came from, for error messages: "file:line" or the override text.
std::string where(const std::string& source, const YAML::Node& node) {
  if (source.rfind("override", 0) == 0) return source;
  const YAML::Mark mark = node.Mark();
  if (mark.line < 0) return source;
  return source + ":" + std::to_string(mark.line + 1);
}

// "a number", "an integer": the article for a type's name.
std::string a_type(const char* name) {
  return std::string(std::string("aeiou").find(name[0]) != std::string::npos ? "an " : "a ") + name;
}

template <class T>
T scalar_as(const YAML::Node& node, const std::string& key, const std::string& origin) {
  if (node.IsNull()) {  // "key:" in a file, "key=" as an override
    if constexpr (std::is_same_v<T, std::string>) return "";
    throw ConfigError(origin + ": " + key + ": expected " + a_type(TypeName<T>::value) + ", got an empty value");
  }
  if (!node.IsScalar()) {
    throw ConfigError(origin + ": " + key + ": expected " + a_type(TypeName<T>::value) + ", got a " +
                      (node.IsSequence() ? "list" : "mapping"));
  }
  try {
    if constexpr (std::is_same_v<T, bool>) {
      return node.as<bool>();
    } else if constexpr (std::is_same_v<T, int64_t>) {
      return node.as<int64_t>();
    } else if constexpr (std::is_same_v<T, double>) {
      const double value = node.as<double>();
      // .inf / .nan are YAML numbers, but no setting means them (an infinite lr trains NaNs).
      if (!std::isfinite(value))
        throw ConfigError(origin + ": " + key + ": expected a finite number, got '" + node.Scalar() + "'");
      return value;
    } else {
      return node.as<std::string>();
    }
  } catch (const YAML::Exception&) {
    throw ConfigError(origin + ": " + key + ": expected " + a_type(TypeName<T>::value) + ", got '" +
                      node.Scalar() + "'");
  }
}

template <class T>
T convert(const YAML::Node& node, const std::string& key, const std::string& origin) {
  if constexpr (std::is_same_v<T, std::vector<std::string>> || std::is_same_v<T, std::vector<int64_t>>) {
    using Item = typename T::value_type;
    if (node.IsNull()) return {};
    if (!node.IsSequence()) {
      throw ConfigError(origin + ": " + key + ": expected " + a_type(TypeName<T>::value) + " like [a, b]");
    }
    T out;
    for (const YAML::Node& item : node) out.push_back(scalar_as<Item>(item, key, origin));
    return out;
  } else {
    return scalar_as<T>(node, key, origin);
  }
}

// yaml-cpp keeps the last of two equal keys in a mapping: a file that sets one twice is refused
// instead (one of the two settings would be silently lost).
void reject_duplicate_keys(const YAML::Node& node, const std::string& prefix, const std::string& source) {
  if (node.IsSequence()) {
    for (const YAML::Node& item : node) reject_duplicate_keys(item, prefix, source);
    return;
  }
  if (!node.IsMap()) return;
  std::map<std::string, YAML::Node> seen;
  for (const auto& entry : node) {
    const std::string name = entry.first.Scalar();
    const std::string key = join_path(prefix, name);
    const auto [first, inserted] = seen.emplace(name, entry.first);
    if (!inserted) {
      throw ConfigError(where(source, entry.first) + ": " + key + " is set twice (first at line " +
                        std::to_string(first->second.Mark().line + 1) + ")");
    }
    reject_duplicate_keys(entry.second, key, source);
  }
}

// --- visitors ------------------------------------------------------------------

// Reads the keys present in a YAML mapping into a section; rejects unknown keys.
class YamlReader {
 public:
  YamlReader(const YAML::Node& node, std::string prefix, std::string source)
      : node_(node), prefix_(std::move(prefix)), source_(std::move(source)) {}

  template <class T>
  void field(const char* name, T& value, const char*) {
    known_.push_back(name);
    const YAML::Node child = node_[name];
    if (child) value = convert<T>(child, join_path(prefix_, name), where(source_, child));
  }

  template <class S>
  void section(const char* name, S& sub) {
    known_.push_back(name);
    const YAML::Node child = node_[name];
    if (!child || child.IsNull()) return;
    const std::string path = join_path(prefix_, name);
    if (!child.IsMap()) throw ConfigError(where(source_, child) + ": " + path + ": expected a mapping");
    YamlReader reader(child, path, source_);
    sub.visit(reader);
    reader.reject_unknown();
  }

  void reject_unknown() const {
    for (const auto& entry : node_) {
      const std::string key = entry.first.as<std::string>();
      if (std::find(known_.begin(), known_.end(), key) != known_.end()) continue;
      std::string best;
      size_t best_distance = 1000;
      for (const std::string& candidate : known_) {
        const size_t d = edit_distance(key, candidate);
        if (d < best_distance) best_distance = d, best = candidate;
      }
      std::string message = where(source_, entry.first) + ": unknown key '" + join_path(prefix_, key) + "'";
      if (best_distance <= std::max<size_t>(2, key.size() / 3)) {
        message += " (did you mean '" + join_path(prefix_, best) + "'?)";
      }
      throw ConfigError(message);
    }
  }

 private:
  const YAML::Node& node_;
  std::string prefix_;
  std::string source_;
  std::vector<std::string> known_;
};

class YamlWriter {
 public:
  explicit YamlWriter(YAML::Emitter& out) : out_(out) {}

  template <class T>
  void field(const char* name, const T& value, const char*) {
    out_ << YAML::Key << name << YAML::Value;
    emit_value(out_, value);
  }

  // One value as to_yaml writes it (lists in flow style, doubles that read back exactly).
  template <class T>
  static void emit_value(YAML::Emitter& out, const T& value) {
    if constexpr (std::is_same_v<T, std::vector<std::string>> || std::is_same_v<T, std::vector<int64_t>>) {
      out << YAML::Flow << YAML::BeginSeq;
      for (const auto& item : value) out << item;
      out << YAML::EndSeq;
    } else if constexpr (std::is_same_v<T, double>) {
      out << format_double(value);
    } else {
      out << value;
    }
  }

  template <class S>
  void section(const char* name, S& sub) {
    out_ << YAML::Key << name << YAML::Value << YAML::BeginMap;
    sub.visit(*this);
    out_ << YAML::EndMap;
  }

 private:
  // Shortest text that reads back as the same double.
  static std::string format_double(double value) {
    for (int precision = 6; precision <= 17; ++precision) {
      std::ostringstream os;
      os.precision(precision);
      os << value;
      if (std::stod(os.str()) == value) {
        // YAML 1.1 readers (PyYAML) need a '.' in the mantissa to see a float.
        std::string text = os.str();
        if (text.find_first_of("n") != std::string::npos || text.find('.') != std::string::npos) return text;
        const size_t e = text.find('e');
        return e == std::string::npos ? text + ".0" : text.insert(e, ".0");
      }
    }
    return std::to_string(value);
  }
  YAML::Emitter& out_;
};

// Visits sections keeping the dotted path of the current one; Derived adds field(), which
// names a leaf with key(name).
template <class Derived>
class DottedVisitor {
 public:
  template <class S>
  void section(const char* name, S& sub) {
    const std::string saved = prefix_;
    prefix_ = join_path(prefix_, name);
    sub.visit(static_cast<Derived&>(*this));
    prefix_ = saved;
  }

 protected:
  std::string key(const char* name) const { return join_path(prefix_, name); }

 private:
  std::string prefix_;
};

// Every leaf as (dotted key, its YAML text), in declaration order: what changed_keys compares.
class LeafTexts : public DottedVisitor<LeafTexts> {
 public:
  template <class T>
  void field(const char* name, const T& value, const char*) {
    YAML::Emitter out;
    YamlWriter::emit_value(out, value);
    leaves.emplace_back(key(name), out.c_str());
  }
  std::vector<std::pair<std::string, std::string>> leaves;
};

class KeyLister : public DottedVisitor<KeyLister> {
 public:
  template <class T>
  void field(const char* name, const T&, const char* help) {
    keys.push_back({key(name), TypeName<T>::value, help});
  }
  std::vector<KeyInfo> keys;
};

void read_document(Config& config, const YAML::Node& root, const std::string& source) {
  if (!root || root.IsNull()) return;
  if (!root.IsMap()) throw ConfigError(source + ": the top level must be a mapping of sections");
  YamlReader reader(root, "", source);
  config.visit(reader);
  reader.reject_unknown();
}

}  // namespace

void apply_override(Config& config, const std::string& text) {
  const size_t eq = text.find('=');
  const std::string key = eq == std::string::npos ? "" : text.substr(0, eq);
  if (eq == std::string::npos || key.empty() || key.find_first_of(" \t") != std::string::npos) {
    throw ConfigError("malformed override '" + text + "': expected dotted.key=value");
  }
  YAML::Node value;
  try {
    value = YAML::Load(text.substr(eq + 1));
  } catch (const YAML::Exception& e) {
    throw ConfigError("override '" + text + "': value is not valid YAML: " + e.msg);
  }
  // Build {a: {b: {c: value}}} and read it like a file: same type and key checks.
  std::vector<std::string> parts;
  std::stringstream stream(key);
  for (std::string part; std::getline(stream, part, '.');) {
    if (part.empty()) throw ConfigError("malformed override '" + text + "': empty key component");
    parts.push_back(part);
  }
  YAML::Node doc = value;
  for (auto it = parts.rbegin(); it != parts.rend(); ++it) {
    YAML::Node parent(YAML::NodeType::Map);
    parent[*it] = doc;
    doc = parent;
  }
  read_document(config, doc, "override '" + text + "'");
}

Config load_config(const std::string& path, const std::vector<std::string>& overrides) {
  Config config;
  if (!path.empty()) {
    if (std::filesystem::is_directory(path)) throw ConfigError(path + ": is a directory, not a config file");
    std::ifstream file(path);
    if (!file) throw ConfigError(path + ": cannot open config file");
    YAML::Node root;
    try {
      root = YAML::Load(file);
    } catch (const YAML::ParserException& e) {
      throw ConfigError(path + ":" + std::to_string(e.mark.line + 1) + ": YAML syntax error: " + e.msg);
    }
    if (root.IsNull()) std::cerr << "chimera: warning: " << path << " holds no settings: every key keeps its default\n";
    reject_duplicate_keys(root, "", path);
    read_document(config, root, path);
  }
  for (const std::string& text : overrides) apply_override(config, text);
  config.validate();
  return config;
}

Config parse_config(const std::string& yaml_text, const std::string& source) {
  Config config;
  YAML::Node root;
  try {
    root = YAML::Load(yaml_text);
  } catch (const YAML::ParserException& e) {
    throw ConfigError(source + ":" + std::to_string(e.mark.line + 1) + ": YAML syntax error: " + e.msg);
  }
  read_document(config, root, source);
  config.validate();
  return config;
}

std::string to_yaml(const Config& config) {
  YAML::Emitter out;
  out << YAML::BeginMap;
  YamlWriter writer(out);
  const_cast<Config&>(config).visit(writer);  // the writer only reads
  out << YAML::EndMap;
  return std::string(out.c_str()) + "\n";
}

std::vector<ConfigChange> changed_keys(const Config& before, const Config& after) {
  LeafTexts a, b;
  const_cast<Config&>(before).visit(a);  // the visitor only reads
  const_cast<Config&>(after).visit(b);
  std::vector<ConfigChange> changes;
  for (size_t i = 0; i < a.leaves.size(); ++i) {
    if (a.leaves[i].second != b.leaves[i].second) {
      changes.push_back({a.leaves[i].first, a.leaves[i].second, b.leaves[i].second});
    }
  }
  return changes;
}

std::vector<KeyInfo> list_keys() {
  Config defaults;
  KeyLister lister;
  defaults.visit(lister);
  return lister.keys;
}

void Config::validate() const {
  const Validator root;
  data.validate(root.section("data"));
  model.validate(root.section("model"));
  train.validate(root.section("train"));
  distill.validate(root.section("distill"));
  pretrain.validate(root.section("pretrain"));
  cache.validate(root.section("cache"));
  optim.validate(root.section("optim"));
  checkpoint.validate(root.section("checkpoint"));
  distributed.validate(root.section("distributed"));
  monitoring.validate(root.section("monitoring"));
  eval.validate(root.section("eval"));
  validation.validate(root.section("validation"));

  // Cross-area checks.
  const Validator m = root.section("model");
  m.require(model.encoder.embed_dim == model.decoder.dim, "decoder.dim",
            "must equal model.encoder.embed_dim (goal patches and memory tokens share the width)",
            model.decoder.dim);
  m.require(model.teacher.dim % model.decoder.dim == 0, "teacher.dim",
            "must be a multiple of model.decoder.dim", model.teacher.dim);
  if (model.student.kind == "kinaema") {
    // The other kinds map their memory to decoder tokens (and, when distillable, to the
    // teacher's bottleneck) with learned linear maps, so only Kinaema's shapes are tied.
    m.require(model.student.dim % model.decoder.dim == 0, "student.dim",
              "must be a multiple of model.decoder.dim (memory is reshaped into decoder tokens)",
              model.student.dim);
    m.require(model.teacher.dim == model.student.dim, "teacher.dim",
              "must equal model.student.dim (bottleneck and memory are distilled value by value)",
              model.teacher.dim);
    m.require(model.teacher.tokens == model.student.slots, "teacher.tokens",
              "must equal model.student.slots", model.teacher.tokens);
  }
  m.require(data.image_size % model.encoder.patch_size == 0, "encoder.patch_size",
            "must divide data.image_size", model.encoder.patch_size);
  root.section("distill").require(distill.bptt == 0 || distill.bptt <= distill.max_len, "bptt",
                                  "must be 0 or <= distill.max_len", distill.bptt);
  root.section("optim").require(optim.warmup_epochs < static_cast<double>(train.epochs), "warmup_epochs",
                                "must be < train.epochs", optim.warmup_epochs);
  // The segment plan (data/segment_plan.h) decides which settings leave a sequence length (the
  // other checks above report settings it cannot judge).
  const bool judged =
      data::SegmentPlan::valid_settings(distill.min_len, distill.max_len, distill.segments, cache.stride);
  root.section("cache").require(
      !judged || data::SegmentPlan::fits(distill.min_len, distill.max_len, distill.segments, cache.stride), "stride",
      "leaves no sequence length in [distill.min_len, distill.max_len] that is a multiple of it with at least one "
      "stride per segment (distill.segments)",
      cache.stride);
}

}  // namespace chimera::config
