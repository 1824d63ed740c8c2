#include "trainer/cache/cache_verify.h"

#include <torch/torch.h>

#include <algorithm>
#include <memory>
#include <set>

#include "checkpoints/folder_lock.h"
#include "common/sha256.h"
#include "data/verified_stamp.h"
#include "trainer/cache/cache_error.h"
#include "trainer/cache/cache_manifest.h"
#include "trainer/cache/shard_reader.h"

namespace chimera::trainer::cache {
namespace {

namespace fs = std::filesystem;

void check_shard(const fs::path& path, const ShardEntry& entry, const CacheManifest& manifest, const data::SegmentPlan& plan,
                 std::vector<int64_t>& seen, VerifyReport& report) {
  const std::string where = path.string();
  auto problem = [&](const std::string& what) { report.problems.push_back(where + ": " + what); };
  std::error_code ec;
  if (!fs::exists(path, ec)) return problem("missing (listed in the manifest)");
  const auto size = static_cast<int64_t>(fs::file_size(path, ec));
  if (size != entry.bytes) {
    problem(std::to_string(size) + " bytes, the manifest says " + std::to_string(entry.bytes) + " (truncated?)");
  }
  const std::string sha = common::Sha256::of_file(path);
  if (sha != entry.sha256) problem("sha256 mismatch (manifest " + entry.sha256 + ", file " + sha + ")");
  report.bytes += size;
  const CacheIdentity& id = manifest.identity;
  std::unique_ptr<ShardReader> reader;
  try {
    reader = std::make_unique<ShardReader>(path, id.dtype, id.slots, id.dim);
  } catch (const CacheError& e) {
    report.problems.push_back(e.what());
    return;
  }
  if (reader->rows() != entry.targets) {
    problem(std::to_string(reader->rows()) + " targets, the manifest says " + std::to_string(entry.targets));
  }
  const auto& eps = reader->episodes();
  if (static_cast<int64_t>(eps.size() / 2) != entry.episodes) {
    problem(std::to_string(eps.size() / 2) + " episodes, the manifest says " + std::to_string(entry.episodes));
  }
  // The index: sorted by (episode, end), and per episode exactly the plan's ends.
  const auto& idx = reader->index();
  size_t row = 0;
  for (size_t e = 0; e + 1 < eps.size(); e += 2) {
    const int64_t episode = eps[e], length = eps[e + 1];
    if (episode < 0 || episode >= id.episodes || episode % manifest.world_size != entry.rank) {
      problem("episode " + std::to_string(episode) + " does not belong to rank " + std::to_string(entry.rank) + " of " +
              std::to_string(manifest.world_size) + " (" + std::to_string(id.episodes) + " episodes)");
    } else {
      seen.push_back(episode);
    }
    for (int64_t end : plan.ends_for_length(length)) {
      if (row >= idx.size() / 2 || idx[2 * row] != episode || idx[2 * row + 1] != end) {
        return problem("index: row " + std::to_string(row) + " should be (episode " + std::to_string(episode) +
                       ", end " + std::to_string(end) + ") for " + plan.describe());
      }
      ++row;
    }
  }
  if (row != idx.size() / 2) problem("index: " + std::to_string(idx.size() / 2 - row) + " rows the plan does not ask for");
  for (int64_t first = 0; first < reader->rows(); first += 256) {
    const int64_t count = std::min<int64_t>(256, reader->rows() - first);
    std::vector<int64_t> rows(count);
    for (int64_t k = 0; k < count; ++k) rows[k] = first + k;
    try {
      if (!torch::isfinite(reader->read_rows(rows).to(torch::kFloat32)).all().item<bool>()) {
        return problem("non-finite targets in rows " + std::to_string(first) + ".." + std::to_string(first + count - 1));
      }
    } catch (const CacheError& e) {
      report.problems.push_back(e.what());
      return;
    }
  }
  report.targets += reader->rows();
}

}  // namespace

VerifyReport verify_cache(const fs::path& dir) {
  VerifyReport report;
  CacheManifest manifest;
  try {
    manifest = CacheManifest::read(dir);
  } catch (const CacheError& e) {
    report.problems.push_back(e.what());
    return report;
  }
  const data::SegmentPlan plan = manifest.identity.plan.plan();
  std::vector<int64_t> seen;
  std::set<std::string> listed;
  for (const auto& entry : manifest.shards) {
    listed.insert(entry.file);
    check_shard(dir / entry.file, entry, manifest, plan, seen, report);
    ++report.shards;
  }
  std::sort(seen.begin(), seen.end());
  if (static_cast<int64_t>(seen.size()) != manifest.identity.episodes ||
      std::adjacent_find(seen.begin(), seen.end()) != seen.end()) {
    report.problems.push_back(dir.string() + ": the shards hold " + std::to_string(seen.size()) +
                              " episodes, the data set has " + std::to_string(manifest.identity.episodes));
  }
  report.episodes = static_cast<int64_t>(seen.size());
  int64_t total = 0;
  for (const auto& entry : manifest.shards) total += entry.targets;
  if (total != manifest.total_targets) {
    report.problems.push_back((dir / kManifestFile).string() + ": counts.targets " +
                              std::to_string(manifest.total_targets) + " != the shards' sum " + std::to_string(total));
  }
  std::error_code ec;
  for (const auto& file : fs::directory_iterator(dir, ec)) {
    const std::string name = file.path().filename().string();
    const bool ours = name == kManifestFile || name == checkpoints::FolderLock::kFileName || name == kVerifiedStampFile;
    if (ours || listed.count(name)) continue;
    report.notes.push_back(file.path().string() + ": not part of the cache (ignored)");
  }
  return report;
}

void require_verified_cache(const fs::path& dir) {
  std::vector<fs::path> files = {dir / kManifestFile};
  for (const auto& entry : CacheManifest::read(dir).shards) files.push_back(dir / entry.file);
  const fs::path stamp = dir / kVerifiedStampFile;
  if (data::stamp_matches(stamp, files)) return;
  const VerifyReport report = verify_cache(dir);
  if (!report.ok()) {
    const size_t more = report.problems.size() - 1;
    throw CacheError(dir.string() + ": refused: " + report.problems.front() +
                     (more ? " (and " + std::to_string(more) + " more: chimera cache verify lists them)" : ""));
  }
  data::write_stamp(stamp, files);
}

}  // namespace chimera::trainer::cache
