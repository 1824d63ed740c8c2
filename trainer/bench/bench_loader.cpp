// `chimera bench loader`: how fast the teacher's batch loader turns data.train into batches
// (HDF5 reads, windows, query views, batch assembly, pinning where a GPU is), with no model,
// for several worker-thread counts. A training step that takes longer than one batch here never
// waits for data; the GPU teacher of docs/results/2026-12-12-h100 waited 17 % of its steps.
// The curriculum is off (T ~ U[train.min_len, train.max_len] throughout: the steady state);
// every thread count reads the same batches in the same order.
#include <algorithm>
#include <chrono>
#include <thread>
#include <vector>

#include "data/batch_loader.h"
#include "trainer/bench/bench_report.h"
#include "trainer/run_setup.h"
#include "trainer/teacher_stage.h"

namespace chimera::bench {
namespace {

// 1, 2, 4, ... up to the machine's cores, and data.loader_threads (what training uses).
std::vector<int64_t> thread_counts(int64_t configured) {
  const int64_t cores = std::max<int64_t>(1, std::thread::hardware_concurrency());
  std::vector<int64_t> counts;
  for (int64_t n = 1; n <= cores; n *= 2) counts.push_back(n);
  counts.push_back(configured);
  std::sort(counts.begin(), counts.end());
  counts.erase(std::unique(counts.begin(), counts.end()), counts.end());
  return counts;
}

int64_t batch_bytes(const data::Batch& batch) {
  int64_t bytes = batch.rgb.nbytes() + batch.odometry.nbytes() + batch.poses.nbytes();
  for (const auto& q : batch.queries) bytes += q.images.nbytes();
  return bytes;
}

}  // namespace

void bench_loader(const BenchArgs& args, Report& report) {
  const config::Config& config = args.config;
  auto dataset = trainer::open_split(config, "train");
  data::BatchOptions batches = trainer::teacher_batch_options(config);
  batches.length_ramp_batches = 0;
  batches.length_hold_batches = 0;
  const auto sampler = trainer::sampler_options(config, dataset->num_episodes(), 0, 1);
  for (int64_t threads : thread_counts(config.data.loader_threads)) {
    data::LoaderOptions loader_options = trainer::loader_options(config);
    loader_options.threads = threads;
    loader_options.prefetch = std::max(loader_options.prefetch, threads);
    data::BatchLoader loader(dataset, sampler, batches, loader_options);
    // Each repetition times a block of batches: a few per thread, so every worker is busy.
    const int64_t block = std::max<int64_t>(4, 2 * threads);
    for (int64_t k = 0; k < args.warmup * block; ++k) loader.next();
    std::vector<double> ms_per_batch;
    int64_t sequences = 0, frames = 0, bytes = 0;
    double seconds = 0;
    for (int r = 0; r < args.repeats; ++r) {
      const auto t0 = std::chrono::steady_clock::now();
      for (int64_t k = 0; k < block; ++k) {
        const data::Batch batch = loader.next();
        sequences += batch.rgb.size(0);
        frames += batch.rgb.size(0) * batch.length;
        bytes += batch_bytes(batch);
      }
      const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      seconds += s;
      ms_per_batch.push_back(1e3 * s / block);
    }
    report.add("loader")
        .set("device", std::string(loader_options.pin_memory ? "cpu (pinned batches)" : "cpu"))
        .set("dtype", std::string("uint8"))
        .set("repeats", int64_t{args.repeats})
        .set("warmup", int64_t{args.warmup})
        .set("threads", threads)
        .set("batch", sampler.batch_size)
        .set("min_len", batches.min_len)
        .set("max_len", batches.max_len)
        .set("image_size", config.data.image_size)
        .set("median_ms", median(ms_per_batch))
        .set("seq_per_s", sequences / seconds)
        .set("frames_per_s", frames / seconds)
        .set("MB_per_s", bytes / seconds / 1e6);
  }
}

}  // namespace chimera::bench
