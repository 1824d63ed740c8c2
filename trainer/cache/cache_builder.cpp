#include "trainer/cache/cache_builder.h"

#include <torch/torch.h>

#include <chrono>
#include <cstdlib>
#include <cstring>
#include <iostream>
#include <sstream>
#include <thread>

#include "checkpoints/durable_file.h"
#include "checkpoints/folder_lock.h"
#include "common/clock.h"
#include "common/sha256.h"
#include "data/image_norm.h"
#include "launch/rank_zero.h"
#include "launch/signals.h"
#include "launch/world.h"
#include "models/pose.h"
#include "monitoring/monitor.h"
#include "trainer/cache/build_progress.h"
#include "trainer/cache/cache_error.h"
#include "trainer/cache/cache_inputs.h"
#include "trainer/cache/cache_manifest.h"
#include "trainer/cache/chunk_file.h"
#include "trainer/cache/prefix_targets.h"
#include "trainer/cache/shard_writer.h"
#include "trainer/run_setup.h"
#include "trainer/teacher_targets.h"
#include "trainer/runtime.h"

namespace chimera::trainer::cache {
namespace {

namespace fs = std::filesystem;
namespace durable = checkpoints::durable;

constexpr const char* kBuildDir = ".build";
constexpr const char* kBuildRecord = "build.yaml";

// What an unfinished build was started with; a resume must match it exactly
// (otherwise committed chunks would mix two different caches).
std::string build_record(const CacheIdentity& id, const config::Config& config, int world) {
  char text[2048];
  std::snprintf(text, sizeof(text),
                "teacher_sha256: %s\ndata_sha256: %s\nepisodes: %lld\nplan: %s\ndtype: %s\nshape: [%lld, %lld]\n"
                "world_size: %d\ncommit_episodes: %lld\nprefix_batch: %lld\ncompression: %lld\n",
                id.teacher_sha256.c_str(), id.data_sha256.c_str(), static_cast<long long>(id.episodes),
                id.plan.describe().c_str(), dtype_name(id.dtype).c_str(), static_cast<long long>(id.slots),
                static_cast<long long>(id.dim), world, static_cast<long long>(config.cache.commit_episodes),
                static_cast<long long>(config.cache.prefix_batch), static_cast<long long>(config.cache.compression));
  return text;
}

std::string first_difference(const std::string& a, const std::string& b) {
  std::istringstream sa(a), sb(b);
  std::string la, lb;
  while (true) {
    const bool ga = static_cast<bool>(std::getline(sa, la)), gb = static_cast<bool>(std::getline(sb, lb));
    if (!ga && !gb) return "";
    if (!ga || !gb || la != lb) return "'" + la + "' there, '" + lb + "' now";
  }
}

std::string rank_dir_name(int rank) {
  char name[32];
  std::snprintf(name, sizeof(name), "rank-%05d", rank);
  return name;
}

struct Chunk {
  std::vector<int64_t> episodes;
  int64_t rows = 0;
  bool committed = false;
};

TargetRows compute_chunk(models::TeacherModel& teacher, data::EpisodeDataset& dataset, const data::SegmentPlan& plan,
                         const std::vector<int64_t>& episodes, const CacheIdentity& id, const config::Config& config,
                         const torch::Device& device) {
  TargetRows rows;
  std::vector<torch::Tensor> parts;
  for (int64_t episode : episodes) {
    int64_t local = 0;
    auto& file = dataset.file_of(episode, local);
    const int64_t length = file.episode_length(local);
    rows.episodes.push_back(episode);
    rows.episodes.push_back(length);
    const auto ends = plan.ends_for_length(length);
    if (ends.empty()) continue;  // shorter than the shortest sequence the plan draws
    const int64_t T = ends.back();
    // Exactly what data::BatchBuilder gives the distiller for a window at the episode start.
    const auto images = data::normalize_on_device(file.read_rgb(local, 0, T), device);  // (T, 3, S, S)
    auto odometry = file.read_odometry(local).narrow(0, 0, T).clone();       // (T, 7)
    odometry[0] = models::identity_pose({}, torch::kFloat32);
    const auto targets =
        episode_prefix_targets(teacher, images, odometry, ends, config.cache.prefix_batch, device, config.train.bf16);
    parts.push_back(encode_targets(targets, id.dtype, "episode " + std::to_string(episode)));
    for (int64_t end : ends) {
      rows.index.push_back(episode);
      rows.index.push_back(end);
    }
  }
  rows.targets = parts.empty() ? torch::empty({0, id.slots, id.dim}, torch::TensorOptions().dtype(torch_dtype(id.dtype)))
                               : torch::cat(parts).contiguous();
  return rows;
}

// Removes temp files a killed process left in this rank's own folder (chunk-*.bin.tmp).
void remove_temp_files(const fs::path& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    if (entry.path().extension() == ".tmp") fs::remove(entry.path(), ec);
  }
}

// One TargetRows per episode: the shard is written episode by episode whatever
// cache.commit_episodes was, so its bytes never depend on the chunking.
std::vector<TargetRows> split_by_episode(const TargetRows& rows) {
  std::vector<TargetRows> out;
  int64_t row = 0;
  for (int64_t e = 0; e < rows.num_episodes(); ++e) {
    TargetRows one;
    one.episodes = {rows.episodes[2 * e], rows.episodes[2 * e + 1]};
    const int64_t first = row;
    while (row < rows.rows() && rows.index[2 * row] == rows.episodes[2 * e]) ++row;
    one.index.assign(rows.index.begin() + 2 * first, rows.index.begin() + 2 * row);
    one.targets = rows.targets.narrow(0, first, row - first).contiguous();
    out.push_back(std::move(one));
  }
  TORCH_CHECK(row == rows.rows(), "chunk rows are not grouped by episode");
  return out;
}

double test_delay_seconds() {
  const char* value = std::getenv("CHIMERA_CACHE_TEST_CHUNK_DELAY_S");
  return value ? std::atof(value) : 0.0;
}

}  // namespace

int run_build_cache(const config::Config& config, BuildSummary* summary) {
  const auto process_start = std::chrono::steady_clock::now();  // train.max_minutes counts from here
  const torch::Device device = training_device(config.train);
  auto& world = launch::World::get();
  auto comm = world.new_communicator(communicator_options(config.distributed), torch::Device(torch::kCPU));
  const int rank = comm->rank(), W = comm->size();
  launch::install_stop_handlers();
  BuildSummary result;

  auto dataset = open_split(config, "train");
  LiveTeacherTargets live(config.distill.teacher_checkpoint, device, config.train.bf16);
  auto& teacher = live.teacher();
  const auto& topt = teacher->options.transformer;
  if (topt.tokens != config.model.student.slots || topt.dim != config.model.student.dim) {
    throw CacheError(live.checkpoint_dir() + ": the teacher's bottleneck is (" + std::to_string(topt.tokens) + ", " +
                     std::to_string(topt.dim) + "), the student's memory (model.student.slots, model.student.dim) is (" +
                     std::to_string(config.model.student.slots) + ", " + std::to_string(config.model.student.dim) +
                     ")");
  }
  const TeacherIdentity teacher_id = teacher_identity(live.checkpoint_dir());
  const CacheIdentity id = wanted_identity(config, *dataset, teacher_id);
  const data::SegmentPlan plan = id.plan.plan();
  const fs::path out = config.cache.out;

  // A complete cache at cache.out: done if it is this one, refused otherwise.
  if (fs::exists(out / kManifestFile)) {
    const auto manifest = CacheManifest::read(out);
    auto diffs = identity_differences(manifest.identity, id, /*plan=*/true, /*dtype=*/true);
    if (manifest.compression != config.cache.compression) diffs.push_back("cache.compression differs");
    if (!diffs.empty()) {
      std::string all;
      for (const auto& d : diffs) all += (all.empty() ? "" : "; ") + d;
      throw CacheError(out.string() + ": holds a complete cache of other inputs (" + all +
                       "); choose another cache.out or remove it");
    }
    if (rank == 0) {
      // A build killed after publishing its manifest may have left its work folder.
      std::error_code ec;
      durable::remove_tree(out / kBuildDir, ec);
      std::cout << "[build-cache] " << out.string() << " is complete (" << manifest.total_targets
                << " targets); nothing to do\n";
    }
    result.already_complete = true;
    result.targets_total = manifest.total_targets;
    if (summary) *summary = result;
    return 0;
  }

  std::unique_ptr<checkpoints::FolderLock> lock;  // one build per cache.out, held by rank 0
  const fs::path build_dir = out / kBuildDir;
  const fs::path rank_dir = build_dir / rank_dir_name(rank);
  const std::string record = build_record(id, config, W);
  launch::rank_zero_checked(*comm, [&] {
    lock = std::make_unique<checkpoints::FolderLock>(out, "cache.out");
    fs::create_directories(build_dir);
    const fs::path record_path = build_dir / kBuildRecord;
    if (fs::exists(record_path)) {
      const std::string found = durable::read_file(record_path);
      if (found != record) {
        throw CacheError(record_path.string() + ": an unfinished build with other inputs or settings (" +
                         first_difference(found, record) + "); remove " + build_dir.string() +
                         " to start over, or build into another cache.out");
      }
      std::cout << "[build-cache] resuming the unfinished build in " << out.string() << "\n";
    } else {
      durable::replace_file(record_path, record);
    }
    std::cout << "[build-cache] teacher " << teacher_id.checkpoint << " (step " << teacher_id.step << "), data "
              << config.data.train << " (" << id.episodes << " episodes), " << id.plan.describe() << ", "
              << dtype_name(id.dtype) << ", " << W << " rank(s)\n";
  });
  fs::create_directories(rank_dir);
  remove_temp_files(rank_dir);
  // In the shared folder only this rank's own shard temp: another rank may be writing its own
  // already (a faster rank's shard.tmp removed under it was a lost shard and a hung job).
  {
    std::error_code ec;
    fs::remove(out / (shard_file_name(rank, W) + ".tmp"), ec);
  }

  // This rank's episodes, in chunks of cache.commit_episodes.
  std::vector<Chunk> chunks;
  int64_t total = 0, done = 0, mine = 0;
  {
    std::vector<int64_t> episodes;
    for (int64_t e = rank; e < id.episodes; e += W) episodes.push_back(e);
    mine = static_cast<int64_t>(episodes.size());
    for (size_t first = 0; first < episodes.size(); first += config.cache.commit_episodes) {
      Chunk chunk;
      const size_t last = std::min(episodes.size(), first + static_cast<size_t>(config.cache.commit_episodes));
      chunk.episodes.assign(episodes.begin() + first, episodes.begin() + last);
      for (int64_t e : chunk.episodes) chunk.rows += static_cast<int64_t>(plan.ends_for_length(dataset->episode_length(e)).size());
      total += chunk.rows;
      chunks.push_back(std::move(chunk));
    }
  }
  int64_t resumed_chunks = 0, episodes_done = 0;
  for (size_t c = 0; c < chunks.size(); ++c) {
    std::string problem;
    const auto path = chunk_path(rank_dir, static_cast<int64_t>(c));
    const auto rows = read_chunk(path, id.dtype, id.slots, id.dim, &problem);
    if (rows && rows->rows() == chunks[c].rows && rows->num_episodes() == static_cast<int64_t>(chunks[c].episodes.size())) {
      chunks[c].committed = true;
      done += chunks[c].rows;
      episodes_done += static_cast<int64_t>(chunks[c].episodes.size());
      ++resumed_chunks;
    } else if (fs::exists(path)) {
      std::cerr << "[build-cache] rank " << rank << ": recomputing " << path.string() << " ("
                << (rows ? std::string("other episodes") : problem) << ")\n";
      std::error_code ec;
      fs::remove(path, ec);
    }
  }
  if (rank == 0 && resumed_chunks > 0) {
    std::cout << "[build-cache] rank 0: " << resumed_chunks << " of " << chunks.size() << " chunks (" << done
              << " targets) already committed, not recomputed\n";
  }

  const auto monitor = start_monitor(config, *comm, "cache");

  BuildProgress progress(total, done, rank, W, rank == 0);
  const double delay = test_delay_seconds();
  const auto start = std::chrono::steady_clock::now();
  int64_t stopped_after = -1;  // the last chunk committed before a signal or train.max_minutes
  for (size_t c = 0; c < chunks.size(); ++c) {
    if (chunks[c].committed) continue;
    const TargetRows rows = compute_chunk(teacher, *dataset, plan, chunks[c].episodes, id, config, device);
    write_chunk(chunk_path(rank_dir, static_cast<int64_t>(c)), rows, id.dtype);
    chunks[c].committed = true;
    result.targets_computed += rows.rows();
    episodes_done += static_cast<int64_t>(chunks[c].episodes.size());
    progress.add(rows.rows(), episodes_done, mine);
    if (monitor) {
      monitor->metrics().on_cache_build(rows.rows());
      monitor->metrics().heartbeat();
    }
    if (delay > 0) std::this_thread::sleep_for(std::chrono::duration<double>(delay));
    const bool time_up =
        config.train.max_minutes > 0 && common::seconds_since(process_start) >= 60.0 * config.train.max_minutes;
    if ((launch::stop_requested() || time_up) && c + 1 < chunks.size()) {
      stopped_after = static_cast<int64_t>(c);
      break;
    }
  }
  // Each rank stops at a chunk boundary of its own; they requeue together (a rank that committed
  // all its chunks resumes at once), so no rank waits in the merge for one that left.
  if (launch::any_rank_flagged(*comm, stopped_after >= 0)) {
    progress.finish(stopped_after >= 0 ? "stopped after committing chunk " + std::to_string(stopped_after) +
                                             "; run again to resume"
                                       : "every chunk committed; stopping with the other ranks; run again to merge");
    if (monitor) monitor->end_run(monitoring::RunEnd::kRequeue);
    return kRequeueExitCode;
  }
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  result.targets_total = total;
  result.targets_per_s = result.targets_computed / std::max(result.seconds, 1e-9);

  // Merge the chunks into this rank's shard (temp + fsync + rename).
  const std::string shard_name = shard_file_name(rank, W);
  {
    ShardWriter writer(out / shard_name, total, mine, id.slots, id.dim, id.dtype, config.cache.compression,
                       {{"format", kFormatName},
                        {"teacher_sha256", id.teacher_sha256},
                        {"data_sha256", id.data_sha256},
                        {"plan", id.plan.describe()},
                        {"dtype", dtype_name(id.dtype)}},
                       {{"format_version", kFormatVersion}, {"rank", rank}, {"world_size", W}});
    for (size_t c = 0; c < chunks.size(); ++c) {
      std::string problem;
      const auto rows = read_chunk(chunk_path(rank_dir, static_cast<int64_t>(c)), id.dtype, id.slots, id.dim, &problem);
      if (!rows) throw std::runtime_error("rank " + std::to_string(rank) + ": committed chunk lost: " + problem);
      for (const auto& episode : split_by_episode(*rows)) writer.append(episode);
    }
    writer.finish();
  }
  const fs::path shard_path = out / shard_name;
  const std::string sha = common::Sha256::of_file(shard_path);
  const auto bytes = static_cast<int64_t>(fs::file_size(shard_path));

  // Rank 0 lists every shard in the manifest, written last and atomically.
  auto info = torch::zeros({3 + 64}, torch::kInt64);
  info[0] = total;
  info[1] = mine;
  info[2] = bytes;
  for (int k = 0; k < 64; ++k) info[3 + k] = static_cast<int64_t>(sha[k]);
  const auto gathered = comm->all_gather(info, "cache-shards");
  launch::rank_zero_checked(*comm, [&] {
    CacheManifest manifest;
    manifest.identity = id;
    manifest.compression = config.cache.compression;
    manifest.world_size = W;
    manifest.created = utc_now();
    manifest.chimera_version = CHIMERA_VERSION;
    manifest.config = config::to_yaml(config);
    for (int r = 0; r < W; ++r) {
      const auto row = gathered[r].contiguous();
      const auto* v = row.data_ptr<int64_t>();
      ShardEntry entry;
      entry.file = shard_file_name(r, W);
      entry.rank = r;
      entry.targets = v[0];
      entry.episodes = v[1];
      entry.bytes = v[2];
      for (int k = 0; k < 64; ++k) entry.sha256.push_back(static_cast<char>(v[3 + k]));
      manifest.total_targets += entry.targets;
      manifest.shards.push_back(entry);
    }
    durable::replace_file(out / kManifestFile, manifest.to_yaml());
    durable::remove_tree(build_dir);
    char line[256];
    std::snprintf(line, sizeof(line), "wrote %s: %lld targets in %d shard(s), %lld computed now (%.4g targets/s on rank 0)",
                  out.c_str(), static_cast<long long>(manifest.total_targets), W,
                  static_cast<long long>(result.targets_computed), result.targets_per_s);
    progress.finish(line);
  });
  if (monitor) monitor->end_run(monitoring::RunEnd::kComplete);
  if (summary) *summary = result;
  return 0;
}

}  // namespace chimera::trainer::cache
