#include "trainer/cache/cache_manifest.h"

#include <yaml-cpp/yaml.h>

#include <cstdio>
#include <ctime>
#include <fstream>
#include <sstream>

#include "trainer/cache/cache_error.h"

namespace chimera::trainer::cache {
namespace {

std::string short_sha(const std::string& sha) { return sha.size() > 12 ? sha.substr(0, 12) + "…" : sha; }

template <class T>
T get(const YAML::Node& node, const char* key, const std::string& where) {
  const YAML::Node value = node[key];
  if (!value) throw CacheError(where + ": missing key '" + key + "'");
  try {
    return value.as<T>();
  } catch (const YAML::Exception&) {
    throw CacheError(where + ": key '" + key + "' has the wrong type");
  }
}

YAML::Node section(const YAML::Node& node, const char* key, const std::string& where) {
  const YAML::Node value = node[key];
  if (!value || !value.IsMap()) throw CacheError(where + ": missing section '" + key + "'");
  return value;
}

}  // namespace

PlanRecord PlanRecord::of(const data::SegmentPlan& plan) {
  return PlanRecord{plan.segments(), plan.stride(), plan.min_len(), plan.max_len()};
}

std::string CacheManifest::to_yaml() const {
  const CacheIdentity& id = identity;
  YAML::Emitter out;
  out << YAML::BeginMap;
  out << YAML::Key << "format" << YAML::Value << kFormatName;
  out << YAML::Key << "format_version" << YAML::Value << kFormatVersion;
  out << YAML::Key << "created" << YAML::Value << created;
  out << YAML::Key << "chimera_version" << YAML::Value << chimera_version;
  out << YAML::Key << "teacher" << YAML::Value << YAML::BeginMap << YAML::Key << "checkpoint" << YAML::Value
      << id.teacher_checkpoint << YAML::Key << "step" << YAML::Value << id.teacher_step << YAML::Key << "sha256"
      << YAML::Value << id.teacher_sha256 << YAML::EndMap;
  out << YAML::Key << "data" << YAML::Value << YAML::BeginMap << YAML::Key << "path" << YAML::Value << id.data_path
      << YAML::Key << "sha256" << YAML::Value << id.data_sha256 << YAML::Key << "episodes" << YAML::Value
      << id.episodes << YAML::EndMap;
  out << YAML::Key << "plan" << YAML::Value << YAML::BeginMap << YAML::Key << "segments" << YAML::Value
      << id.plan.segments << YAML::Key << "stride" << YAML::Value << id.plan.stride << YAML::Key << "min_len"
      << YAML::Value << id.plan.min_len << YAML::Key << "max_len" << YAML::Value << id.plan.max_len << YAML::EndMap;
  out << YAML::Key << "targets" << YAML::Value << YAML::BeginMap << YAML::Key << "dtype" << YAML::Value
      << dtype_name(id.dtype) << YAML::Key << "storage" << YAML::Value
      << (id.dtype == TargetDtype::kBFloat16 ? "uint16" : dtype_name(id.dtype)) << YAML::Key << "shape"
      << YAML::Value << YAML::Flow << YAML::BeginSeq << id.slots << id.dim << YAML::EndSeq << YAML::Key
      << "compression" << YAML::Value << compression << YAML::EndMap;
  out << YAML::Key << "counts" << YAML::Value << YAML::BeginMap << YAML::Key << "episodes" << YAML::Value
      << id.episodes << YAML::Key << "targets" << YAML::Value << total_targets << YAML::Key << "shards"
      << YAML::Value << static_cast<int64_t>(shards.size()) << YAML::EndMap;
  out << YAML::Key << "world_size" << YAML::Value << world_size;
  out << YAML::Key << "shards" << YAML::Value << YAML::BeginSeq;
  for (const auto& s : shards) {
    out << YAML::BeginMap << YAML::Key << "file" << YAML::Value << s.file << YAML::Key << "rank" << YAML::Value
        << s.rank << YAML::Key << "episodes" << YAML::Value << s.episodes << YAML::Key << "targets" << YAML::Value
        << s.targets << YAML::Key << "bytes" << YAML::Value << s.bytes << YAML::Key << "sha256" << YAML::Value
        << s.sha256 << YAML::EndMap;
  }
  out << YAML::EndSeq;
  out << YAML::Key << "config" << YAML::Value << YAML::Literal << config;
  out << YAML::EndMap;
  return std::string(out.c_str()) + "\n";
}

CacheManifest CacheManifest::parse(const std::string& text, const std::string& where) {
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw CacheError(where + ": not valid YAML (line " + std::to_string(e.mark.line + 1) + ")");
  }
  if (!root.IsMap()) throw CacheError(where + ": not a cache manifest");
  if (get<std::string>(root, "format", where) != kFormatName) {
    throw CacheError(where + ": format is not " + std::string(kFormatName));
  }
  const auto version = get<int64_t>(root, "format_version", where);
  if (version != kFormatVersion) {
    throw CacheError(where + ": format_version " + std::to_string(version) + " (this chimera reads " +
                     std::to_string(kFormatVersion) + ")");
  }
  CacheManifest m;
  CacheIdentity& id = m.identity;
  m.created = get<std::string>(root, "created", where);
  m.chimera_version = get<std::string>(root, "chimera_version", where);
  const auto teacher = section(root, "teacher", where);
  id.teacher_checkpoint = get<std::string>(teacher, "checkpoint", where + ": teacher");
  id.teacher_step = get<int64_t>(teacher, "step", where + ": teacher");
  id.teacher_sha256 = get<std::string>(teacher, "sha256", where + ": teacher");
  const auto data = section(root, "data", where);
  id.data_path = get<std::string>(data, "path", where + ": data");
  id.data_sha256 = get<std::string>(data, "sha256", where + ": data");
  id.episodes = get<int64_t>(data, "episodes", where + ": data");
  const auto plan = section(root, "plan", where);
  id.plan.segments = get<int64_t>(plan, "segments", where + ": plan");
  id.plan.stride = get<int64_t>(plan, "stride", where + ": plan");
  id.plan.min_len = get<int64_t>(plan, "min_len", where + ": plan");
  id.plan.max_len = get<int64_t>(plan, "max_len", where + ": plan");
  try {
    (void)id.plan.plan();
  } catch (const std::invalid_argument& e) {
    throw CacheError(where + ": plan: " + e.what());
  }
  const auto targets = section(root, "targets", where);
  id.dtype = parse_dtype(get<std::string>(targets, "dtype", where + ": targets"));
  const auto shape = get<std::vector<int64_t>>(targets, "shape", where + ": targets");
  if (shape.size() != 2 || shape[0] <= 0 || shape[1] <= 0) throw CacheError(where + ": targets.shape must be [S, E]");
  id.slots = shape[0];
  id.dim = shape[1];
  m.compression = get<int64_t>(targets, "compression", where + ": targets");
  const auto counts = section(root, "counts", where);
  m.total_targets = get<int64_t>(counts, "targets", where + ": counts");
  m.world_size = get<int64_t>(root, "world_size", where);
  const YAML::Node shards = root["shards"];
  if (!shards || !shards.IsSequence()) throw CacheError(where + ": missing list 'shards'");
  for (size_t i = 0; i < shards.size(); ++i) {
    const std::string w = where + ": shards[" + std::to_string(i) + "]";
    ShardEntry s;
    s.file = get<std::string>(shards[i], "file", w);
    s.rank = get<int64_t>(shards[i], "rank", w);
    s.episodes = get<int64_t>(shards[i], "episodes", w);
    s.targets = get<int64_t>(shards[i], "targets", w);
    s.bytes = get<int64_t>(shards[i], "bytes", w);
    s.sha256 = get<std::string>(shards[i], "sha256", w);
    if (s.file.find('/') != std::string::npos) throw CacheError(w + ": file must be a plain file name");
    m.shards.push_back(s);
  }
  if (static_cast<int64_t>(m.shards.size()) != m.world_size) {
    throw CacheError(where + ": lists " + std::to_string(m.shards.size()) + " shards for world_size " +
                     std::to_string(m.world_size));
  }
  if (root["config"]) m.config = root["config"].as<std::string>("");
  return m;
}

CacheManifest CacheManifest::read(const std::filesystem::path& dir) {
  const auto path = dir / kManifestFile;
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    throw CacheError(dir.string() + ": not a teacher-target cache (no " + kManifestFile +
                     "; build it with `chimera build-cache`, or it is an unfinished build)");
  }
  std::stringstream text;
  text << in.rdbuf();
  return parse(text.str(), path.string());
}

std::vector<std::string> identity_differences(const CacheIdentity& cache, const CacheIdentity& wanted, bool plan,
                                              bool dtype) {
  std::vector<std::string> out;
  if (cache.teacher_sha256 != wanted.teacher_sha256) {
    out.push_back("teacher checkpoint: the cache was built from " + cache.teacher_checkpoint + " (sha256 " +
                  short_sha(cache.teacher_sha256) + "), not from " + wanted.teacher_checkpoint + " (sha256 " +
                  short_sha(wanted.teacher_sha256) + ")");
  }
  if (cache.data_sha256 != wanted.data_sha256 || cache.episodes != wanted.episodes) {
    out.push_back("data set: the cache was built from " + cache.data_path + " (" + std::to_string(cache.episodes) +
                  " episodes, data sha256 " + short_sha(cache.data_sha256) + "), not from " + wanted.data_path +
                  " (" + std::to_string(wanted.episodes) + " episodes, data sha256 " +
                  short_sha(wanted.data_sha256) + ")");
  }
  if (plan && !(cache.plan == wanted.plan)) {
    out.push_back("segment plan: the cache has " + cache.plan.describe() + ", wanted " + wanted.plan.describe());
  }
  if (dtype && cache.dtype != wanted.dtype) {
    out.push_back("cache.dtype: the cache has " + dtype_name(cache.dtype) + ", wanted " + dtype_name(wanted.dtype));
  }
  if (cache.slots != wanted.slots || cache.dim != wanted.dim) {
    out.push_back("target shape: the cache has (" + std::to_string(cache.slots) + ", " + std::to_string(cache.dim) +
                  "), wanted (" + std::to_string(wanted.slots) + ", " + std::to_string(wanted.dim) +
                  ") (model.student.slots, model.student.dim)");
  }
  return out;
}

std::string shard_file_name(int64_t rank, int64_t world_size) {
  char name[64];
  std::snprintf(name, sizeof(name), "shard-%05lld-of-%05lld.h5", static_cast<long long>(rank),
                static_cast<long long>(world_size));
  return name;
}

std::string utc_now() {
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  char text[32];
  std::strftime(text, sizeof(text), "%Y-%m-%dT%H:%M:%SZ", &tm);
  return text;
}

}  // namespace chimera::trainer::cache
