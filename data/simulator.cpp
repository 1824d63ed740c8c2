#include "data/simulator.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <map>
#include <thread>

#include "data/episode_schema.h"
#include "data/episode_writer.h"
#include "data/split_seeds.h"

namespace chimera::data {

SimulateResult simulate_split(const SimulateOptions& o, const std::function<void(int64_t, int64_t)>& progress) {
  const auto t0 = std::chrono::steady_clock::now();
  const int64_t N = o.episodes;
  if (N < 1 || N > kSeedStride) throw std::invalid_argument("simulate: episodes must be in [1, 10^6]");
  std::vector<int64_t> seeds(N);
  for (int64_t i = 0; i < N; ++i) seeds[i] = scene_seed(o.split, o.seed, i);

  EpisodeFileHeader header;
  header.split = o.split;
  header.episodes = N;
  header.length = o.episode.length;
  header.alt_per_episode = o.episode.alt_count;
  header.forward_m = o.episode.motion.forward_m;
  header.turn_deg = o.episode.motion.turn_deg;
  header.alt_radius_m = o.episode.alt_radius_m;
  header.odometry_noise = o.episode.odometry_noise;
  header.odometry_error = o.episode.odometry_error;
  header.camera = o.episode.camera;
  header.compression = o.compression;
  EpisodeWriter writer(o.out, header);

  int64_t threads = o.threads > 0 ? o.threads : std::max(1u, std::thread::hardware_concurrency());
  threads = std::min(threads, N);
  const int64_t window = 2 * threads;  // episodes held in memory ahead of the writer
  std::mutex m;
  std::condition_variable cv;
  std::map<int64_t, Episode> ready;
  std::atomic<int64_t> next{0};
  int64_t written = 0;
  std::exception_ptr failure;
  std::vector<std::thread> pool;
  for (int64_t w = 0; w < threads; ++w)
    pool.emplace_back([&] {
      for (;;) {
        int64_t i;
        {
          std::unique_lock<std::mutex> lock(m);
          cv.wait(lock, [&] { return failure || next.load() - written < window || next.load() >= N; });
          if (failure || next.load() >= N) return;
          i = next++;
        }
        try {
          Episode ep = simulate_episode(seeds[i], o.episode);
          std::lock_guard<std::mutex> lock(m);
          ready.emplace(i, std::move(ep));
        } catch (...) {
          std::lock_guard<std::mutex> lock(m);
          if (!failure) failure = std::current_exception();
        }
        cv.notify_all();
      }
    });
  try {
    for (int64_t i = 0; i < N; ++i) {
      Episode ep;
      {
        std::unique_lock<std::mutex> lock(m);
        cv.wait(lock, [&] { return failure || ready.count(i); });
        if (failure) break;
        ep = std::move(ready[i]);
        ready.erase(i);
      }
      writer.write(i, ep);
      {
        std::lock_guard<std::mutex> lock(m);
        written = i + 1;
      }
      cv.notify_all();
      if (progress) progress(i + 1, N);
    }
  } catch (...) {
    std::lock_guard<std::mutex> lock(m);
    if (!failure) failure = std::current_exception();
  }
  cv.notify_all();
  for (auto& t : pool) t.join();
  if (failure) std::rethrow_exception(failure);  // the writer's destructor removes the temporary file

  nlohmann::json manifest;
  manifest["seed"] = o.seed;
  manifest["scene_seeds"] = {{"first", seeds.front()}, {"last", seeds.back()}, {"count", N}};
  manifest["motion_radius_m"] = o.episode.motion.radius_m;
  if (!o.config.is_null()) manifest["config"] = o.config;
  SimulateResult result;
  result.manifest = writer.finish(manifest);
  result.path = o.out;
  result.episodes = N;
  result.frames = N * (o.episode.length + o.episode.alt_count);
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return result;
}

}  // namespace chimera::data
