#include "data/batch_builder.h"

#include <algorithm>
#include <cmath>

#include "data/rng.h"
#include "models/pose.h"

namespace chimera::data {
namespace {

using torch::indexing::Slice;

// k distinct elements of `pool` (partial Fisher–Yates), sorted.
std::vector<int64_t> choose(std::vector<int64_t> pool, int64_t k, Rng& rng) {
  const auto n = static_cast<int64_t>(pool.size());
  k = std::min(k, n);
  for (int64_t i = 0; i < k; ++i) std::swap(pool[i], pool[rng.uniform_int(i, n - 1)]);
  pool.resize(k);
  std::sort(pool.begin(), pool.end());
  return pool;
}

struct Sample {
  int64_t episode, local, start;
  EpisodeFile* file;
  torch::Tensor poses;       // (T, 7) window
  torch::Tensor alt_poses;   // (A, 7)
  torch::Tensor first_seen;  // (A,)
};

}  // namespace

BatchBuilder::BatchBuilder(std::shared_ptr<EpisodeDataset> dataset, BatchOptions options)
    : dataset_(std::move(dataset)),
      options_(options),
      plan_(options.min_len, options.max_len, options.segments, options.stride) {}

int64_t BatchBuilder::longest_at(int64_t batch_index) const {
  const int64_t ramp = options_.length_ramp_batches;
  if (ramp <= 0) return options_.max_len;
  const int64_t into_ramp = batch_index + 1 - options_.length_hold_batches;  // <= 0: still holding
  if (into_ramp <= 0) return options_.min_len;
  if (into_ramp >= ramp) return options_.max_len;
  const int64_t span = options_.max_len - options_.min_len;
  return options_.min_len + (span * into_ramp + ramp - 1) / ramp;
}

Batch BatchBuilder::build(const std::vector<int64_t>& episodes, uint64_t seed, int64_t batch_index) const {
  TORCH_CHECK(!episodes.empty(), "BatchBuilder: empty batch");
  Rng rng(seed);
  const auto B = static_cast<int64_t>(episodes.size());
  std::vector<Sample> samples(B);
  int64_t min_length = INT64_MAX;
  for (int64_t b = 0; b < B; ++b) {
    samples[b].episode = episodes[b];
    samples[b].file = &dataset_->file_of(episodes[b], samples[b].local);
    min_length = std::min(min_length, samples[b].file->episode_length(samples[b].local));
  }
  // T depends on the batch seed only, everything per sample on (seed, episode):
  // a global batch split over ranks draws exactly what one rank would draw.
  const SegmentDraw segments = plan_.draw(rng, longest_at(batch_index), min_length);
  const int64_t T = segments.length;
  std::vector<Rng> sample_rng;
  for (int64_t b = 0; b < B; ++b) sample_rng.emplace_back(mix_seed(seed, static_cast<uint64_t>(episodes[b])));
  const double radius = dataset_->alt_radius_m();

  Batch batch;
  batch.length = T;
  batch.segment_ends = segments.ends;
  // (B, T, S, S, 3) uint8 as stored: normalized on the device (image_norm.h). Each sample's
  // frames are read straight into their slice.
  const int64_t S = samples[0].file->info().image_size;
  const auto images = torch::TensorOptions().dtype(torch::kUInt8).pinned_memory(options_.pinned);
  batch.rgb = torch::empty({B, T, S, S, 3}, images);
  std::vector<torch::Tensor> odom(B), poses(B);
  for (int64_t b = 0; b < B; ++b) {
    Sample& s = samples[b];
    const int64_t len = s.file->episode_length(s.local);
    s.start = options_.random_window ? sample_rng[b].uniform_int(0, len - T) : 0;
    s.file->read_rgb_into(s.local, s.start, T, batch.rgb[b]);
    s.poses = s.file->read_poses(s.local).narrow(0, s.start, T).contiguous();
    odom[b] = s.file->read_odometry(s.local).narrow(0, s.start, T).clone();
    odom[b][0] = models::identity_pose({}, torch::kFloat32);
    s.alt_poses = s.file->read_alt_poses(s.local);
    s.first_seen = s.file->read_alt_first_seen(s.local);
    poses[b] = s.poses;
    batch.episodes.push_back(s.episode);
    batch.starts.push_back(s.start);
  }
  batch.odometry = torch::stack(odom);
  batch.poses = torch::stack(poses);

  for (int64_t end : segments.ends) {
    const int64_t step = end - 1;
    std::vector<std::vector<int64_t>> obs(B), alt(B);
    int64_t Q = 0;
    for (int64_t b = 0; b < B; ++b) {
      const Sample& s = samples[b];
      std::vector<int64_t> frames(step + 1);
      for (int64_t t = 0; t <= step; ++t) frames[t] = t;
      const int64_t n_obs = options_.observed_queries < 0 ? step + 1 : options_.observed_queries;
      obs[b] = choose(frames, n_obs, sample_rng[b]);
      // Eligible alternative views.
      std::vector<int64_t> eligible;
      const auto fs = s.first_seen.accessor<int32_t, 1>();
      const auto ap = s.alt_poses.accessor<float, 2>();
      const auto wp = s.poses.accessor<float, 2>();
      for (int64_t a = 0; a < s.first_seen.size(0); ++a) {
        const int64_t f = fs[a];
        bool ok = f >= s.start && f <= s.start + step;
        if (!ok && f < s.start)
          for (int64_t t = 0; t <= step && !ok; ++t)
            ok = std::hypot(wp[t][0] - ap[a][0], wp[t][2] - ap[a][2]) <= radius;
        if (ok) eligible.push_back(a);
      }
      const int64_t n_alt = options_.alt_queries < 0 ? n_obs : options_.alt_queries;
      alt[b] = choose(eligible, n_alt, sample_rng[b]);
      Q = std::max<int64_t>(Q, static_cast<int64_t>(obs[b].size() + alt[b].size()));
      if (options_.observed_queries >= 0 && options_.alt_queries >= 0)
        Q = std::max(Q, options_.observed_queries + options_.alt_queries);
    }
    QuerySet qs;
    qs.step = step;
    qs.images = torch::zeros({B, Q, S, S, 3}, images);  // padding: masked by `valid` when normalized
    qs.translation = torch::zeros({B, Q, 3});
    qs.rotation = torch::eye(3).expand({B, Q, 3, 3}).clone();
    qs.is_alt = torch::zeros({B, Q}, torch::kBool);
    qs.valid = torch::zeros({B, Q}, torch::kBool);
    qs.frame_index = torch::full({B, Q}, -1, torch::kInt64);
    for (int64_t b = 0; b < B; ++b) {
      const Sample& s = samples[b];
      const auto no = static_cast<int64_t>(obs[b].size()), na = static_cast<int64_t>(alt[b].size());
      if (no + na == 0) continue;
      std::vector<torch::Tensor> qpose;
      if (no > 0) {
        auto idx = torch::tensor(obs[b], torch::kInt64);
        qs.images[b].narrow(0, 0, no).copy_(batch.rgb[b].index_select(0, idx));
        qpose.push_back(s.poses.index_select(0, idx));
        qs.frame_index[b].narrow(0, 0, no).copy_(idx);
      }
      if (na > 0) {
        auto idx = torch::tensor(alt[b], torch::kInt64);
        qs.images[b].narrow(0, no, na).copy_(s.file->read_alt_rgb_at(s.local, alt[b]));
        qpose.push_back(s.alt_poses.index_select(0, idx));
        qs.is_alt[b].narrow(0, no, na).fill_(true);
      }
      auto rel = models::relative_pose(s.poses[step].unsqueeze(0).to(torch::kFloat64),
                                       torch::cat(qpose).to(torch::kFloat64));
      qs.translation[b].narrow(0, 0, no + na).copy_(rel.translation);
      qs.rotation[b].narrow(0, 0, no + na).copy_(rel.rotation);
      qs.valid[b].narrow(0, 0, no + na).fill_(true);
    }
    batch.queries.push_back(std::move(qs));
  }
  return batch;
}

}  // namespace chimera::data
