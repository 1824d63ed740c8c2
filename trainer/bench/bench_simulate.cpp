// `chimera bench simulate`: rendering rate of the built-in simulator, in frames/s
// per core (single-threaded renders of random free poses in procedural scenes,
// divided by the thread's CPU time, so a busy machine does not distort it; the
// wall-clock rate is reported beside it), plus the multi-threaded end-to-end
// episode rate (scene, agent, rendering, alternative views).
#include <time.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <thread>
#include <vector>

#include "common/clock.h"
#include "data/episode_simulator.h"
#include "data/renderer.h"
#include "data/rng.h"
#include "data/scene.h"
#include "trainer/bench/bench_report.h"

namespace chimera::bench {
namespace {

double thread_cpu_seconds() {
  timespec t;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return t.tv_sec + 1e-9 * t.tv_nsec;
}

}  // namespace

void bench_simulate(const BenchArgs& args, Report& report) {
  const auto& d = args.config.data;
  for (int64_t size : {d.image_size, int64_t{112}}) {
    data::Camera camera;
    camera.image_size = size;
    camera.hfov_deg = d.hfov_deg;
    camera.camera_height = d.camera_height_m;
    const data::Renderer renderer(camera);
    // Free poses in a few scenes.
    std::vector<data::Scene> scenes;
    for (int s = 0; s < 4; ++s) scenes.emplace_back(1000 + s);
    struct P {
      int scene;
      double x, z, yaw;
    };
    std::vector<P> poses;
    data::Rng rng(7);
    while (poses.size() < 256) {
      const int s = static_cast<int>(rng.uniform_int(0, 3));
      const double x = rng.uniform(0, scenes[s].width() * data::Scene::kCell);
      const double z = rng.uniform(0, scenes[s].depth() * data::Scene::kCell);
      if (scenes[s].is_free(x, z, 0.15)) poses.push_back({s, x, z, rng.uniform(-M_PI, M_PI)});
    }
    std::vector<uint8_t> image(renderer.frame_bytes());
    const int frames = size <= 32 ? 20000 : 4000;
    std::vector<double> rates, wall_rates;
    for (int r = 0; r < args.warmup + args.repeats; ++r) {
      const auto t0 = std::chrono::steady_clock::now();
      const double c0 = thread_cpu_seconds();
      for (int k = 0; k < frames; ++k) {
        const P& p = poses[k % poses.size()];
        renderer.render(scenes[p.scene], p.x, p.z, p.yaw, image.data());
      }
      if (r >= args.warmup) {
        rates.push_back(frames / std::max(1e-9, thread_cpu_seconds() - c0));
        wall_rates.push_back(frames / common::seconds_since(t0));
      }
    }
    report.add("render")
        .set("image_size", size)
        .set("threads", int64_t{1})
        .set("frames_per_s_per_core", median(rates))
        .set("frames_per_s_wall", median(wall_rates));
    if (size == 112 && d.image_size == 112) break;
  }
  // End to end: one episode per thread (scene, agent, rendering, alternative views).
  data::EpisodeOptions o;
  o.length = std::min<int64_t>(d.episode_length, 200);
  o.alt_count = std::min<int64_t>(d.alt_per_episode, 50);
  o.camera.image_size = d.image_size;
  const int64_t threads = std::max(1u, std::thread::hardware_concurrency());
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<std::thread> pool;
  std::vector<double> cpu(threads);
  for (int64_t t = 0; t < threads; ++t)
    pool.emplace_back([&, t] {
      const double c0 = thread_cpu_seconds();
      data::simulate_episode(5000 + t, o);
      cpu[t] = thread_cpu_seconds() - c0;
    });
  for (auto& th : pool) th.join();
  const double sec = common::seconds_since(t0);
  double cpu_total = 0;
  for (double c : cpu) cpu_total += c;
  report.add("episode")
      .set("image_size", d.image_size)
      .set("threads", threads)
      .set("length", o.length)
      .set("alt", o.alt_count)
      .set("frames_per_s_wall", threads * (o.length + o.alt_count) / sec)
      .set("frames_per_s_per_core", threads * (o.length + o.alt_count) / std::max(1e-9, cpu_total));
}

}  // namespace chimera::bench
