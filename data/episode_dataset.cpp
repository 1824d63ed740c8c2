#include "data/episode_dataset.h"

#include <algorithm>
#include <filesystem>

#include "data/verified_stamp.h"

namespace chimera::data {

EpisodeDataset::EpisodeDataset(const std::string& path, int64_t chunk_cache_mb) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (fs::is_directory(path, ec)) {
    for (const auto& entry : fs::directory_iterator(path))
      if (entry.path().extension() == ".h5") paths_.push_back(entry.path().string());
    std::sort(paths_.begin(), paths_.end());
    if (paths_.empty()) throw DataError(path + ": directory holds no *.h5 episode files");
  } else {
    paths_.push_back(path);
  }
  for (const auto& p : paths_) {
    verify_against_manifest(p);  // a file edited or damaged since it was written is refused here
    files_.push_back(std::make_unique<EpisodeFile>(p, chunk_cache_mb));
  }
}

void EpisodeDataset::index() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (indexed_) return;
  offsets_ = {0};
  for (auto& f : files_) {
    const auto& info = f->info();
    if (info.image_size != files_.front()->info().image_size)
      throw DataError(info.path + ": image_size " + std::to_string(info.image_size) + " differs from " +
                      files_.front()->path());
    offsets_.push_back(offsets_.back() + info.episodes);
  }
  indexed_ = true;
}

int64_t EpisodeDataset::num_episodes() {
  index();
  return offsets_.back();
}
int64_t EpisodeDataset::image_size() {
  index();
  return files_.front()->info().image_size;
}
double EpisodeDataset::alt_radius_m() {
  index();
  return files_.front()->info().alt_radius_m;
}

EpisodeFile& EpisodeDataset::file_of(int64_t episode, int64_t& local) {
  index();
  if (episode < 0 || episode >= offsets_.back())
    throw DataError(paths_.front() + ": episode " + std::to_string(episode) + " out of range [0, " +
                    std::to_string(offsets_.back()) + ")");
  const auto it = std::upper_bound(offsets_.begin(), offsets_.end(), episode);
  const size_t k = static_cast<size_t>(it - offsets_.begin()) - 1;
  local = episode - offsets_[k];
  return *files_[k];
}

int64_t EpisodeDataset::episode_length(int64_t episode) {
  int64_t local;
  EpisodeFile& f = file_of(episode, local);
  return f.episode_length(local);
}

}  // namespace chimera::data
