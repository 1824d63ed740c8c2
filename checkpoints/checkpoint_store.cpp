#include "checkpoints/checkpoint_store.h"

#include <algorithm>
#include <iostream>
#include <regex>
#include <stdexcept>

#include "checkpoints/durable_file.h"

namespace chimera::checkpoints {
namespace fs = std::filesystem;

namespace {

void emit(const WarnFn& warn, const std::string& message) {
  if (warn) {
    warn(message);
  } else {
    std::cerr << "checkpoint: warning: " << message << "\n";
  }
}

}  // namespace

std::vector<CheckpointStore::Entry> CheckpointStore::list(const fs::path& checkpoints_dir) {
  std::vector<Entry> out;
  std::error_code ec;
  if (!fs::is_directory(checkpoints_dir, ec)) return out;
  static const std::regex kName("step-([0-9]+)");
  for (const auto& entry : fs::directory_iterator(checkpoints_dir, ec)) {
    std::smatch match;
    const std::string name = entry.path().filename().string();
    if (!entry.is_directory() || !std::regex_match(name, match, kName)) continue;
    if (!fs::exists(entry.path() / Manifest::kFileName)) continue;
    out.push_back({std::stoll(match[1].str()), entry.path()});
  }
  std::sort(out.begin(), out.end(), [](const Entry& a, const Entry& b) { return a.step < b.step; });
  return out;
}

std::optional<fs::path> CheckpointStore::latest(const fs::path& checkpoints_dir) {
  const fs::path pointer = checkpoints_dir / kLatestFile;
  std::error_code ec;
  if (!fs::exists(pointer, ec)) return std::nullopt;
  std::string name = durable::read_file(pointer);
  name.erase(std::remove_if(name.begin(), name.end(), [](char c) { return c == '\n' || c == '\r' || c == ' '; }),
             name.end());
  if (name.empty() || name.find('/') != std::string::npos) return std::nullopt;
  return checkpoints_dir / name;
}

std::optional<Checkpoint> CheckpointStore::latest_valid(const fs::path& checkpoints_dir, const WarnFn& warn) {
  std::vector<fs::path> candidates;
  const auto pointed = latest(checkpoints_dir);
  if (pointed) candidates.push_back(*pointed);
  const auto entries = list(checkpoints_dir);
  for (auto it = entries.rbegin(); it != entries.rend(); ++it) {
    if (!pointed || it->dir != *pointed) candidates.push_back(it->dir);
  }
  std::string reasons;
  for (const auto& dir : candidates) {
    try {
      return Checkpoint::open(dir, /*verify=*/true);
    } catch (const std::invalid_argument& e) {
      emit(warn, "skipping checkpoint " + dir.string() + ": " + e.what());
      reasons += std::string(reasons.empty() ? "" : "; ") + e.what();
    }
  }
  if (!candidates.empty()) {
    throw std::invalid_argument("no valid checkpoint in " + checkpoints_dir.string() + " (" + reasons + ")");
  }
  return std::nullopt;
}

std::optional<Checkpoint> CheckpointStore::resume(const fs::path& run_dir, const std::string& spec, const WarnFn& warn) {
  if (spec.empty()) return std::nullopt;
  if (spec == "auto") return latest_valid(checkpoints_dir(run_dir), warn);
  return Checkpoint::open(spec, /*verify=*/true);
}

fs::path CheckpointStore::resolve(const fs::path& path, const WarnFn& warn) {
  std::error_code ec;
  if (fs::exists(path / Manifest::kFileName, ec)) return path;
  if (!fs::is_directory(path, ec)) throw std::invalid_argument(path.string() + ": no such checkpoint directory");
  fs::path dir = path;
  if (!fs::exists(path / kLatestFile, ec) && fs::is_directory(path / "checkpoints", ec)) dir = path / "checkpoints";
  if (!fs::exists(dir / kLatestFile, ec) && list(dir).empty()) {
    throw std::invalid_argument(path.string() + ": not a checkpoint (no manifest.yaml) and holds no checkpoints");
  }
  auto found = latest_valid(dir, warn);
  if (!found) throw std::invalid_argument(path.string() + ": holds no checkpoint");
  return found->dir();
}

}  // namespace chimera::checkpoints
