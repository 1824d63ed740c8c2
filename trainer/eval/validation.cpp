#include "trainer/eval/validation.h"

#include <torch/torch.h>

#include <filesystem>

#include "data/episode_dataset.h"
#include "data/image_norm.h"
#include "models/losses.h"
#include "trainer/eval/accuracy.h"
#include "trainer/run_setup.h"

namespace chimera::trainer {
namespace {

std::shared_ptr<data::EpisodeDataset> open_validation_data(const config::Config& config) {
  if (config.validation.data.empty()) return open_split(config, "val");
  if (!std::filesystem::exists(config.validation.data)) {
    throw std::runtime_error("validation.data: " + config.validation.data + " does not exist");
  }
  return std::make_shared<data::EpisodeDataset>(config.validation.data, config.data.chunk_cache_mb);
}

}  // namespace

LiveValidation::LiveValidation(const config::Config& config, LoadedModel model, int64_t default_seq_len,
                               const torch::Device& device, launch::Communicator& comm)
    : model_(std::move(model)),
      device_(device),
      comm_(comm),
      dataset_(open_validation_data(config)),
      seq_len_(config.validation.seq_len > 0 ? config.validation.seq_len : default_seq_len) {
  episodes_ = episodes_at_least(*dataset_, config.validation.data.empty() ? "data.val" : "validation.data", seq_len_,
                                config.validation.episodes);
}

LiveValidation::~LiveValidation() = default;

ValidationPoint LiveValidation::operator()(int64_t step) {
  torch::NoGradGuard no_grad;
  model_.refresh();
  AccuracyCounter counter;
  double rpe_sum = 0;
  for (size_t i = comm_.rank(); i < episodes_.size(); i += comm_.size()) {  // this rank's share
    int64_t local = 0;
    auto& file = dataset_->file_of(episodes_[i], local);
    const auto images = data::normalize_on_device(file.read_rgb(local, 0, seq_len_), device_).unsqueeze(0);
    const auto odometry = file.read_odometry(local).narrow(0, 0, seq_len_).unsqueeze(0).to(device_);
    const EpisodeMemories memories = memories_of(model_, images, odometry, {seq_len_}, false);
    const StepQueries q = EpisodeQueries(file, local, seq_len_, false).at(seq_len_, device_);
    if (q.empty()) continue;
    const auto pred = decode(model_, memories.at_grid, 0, q.goals).to(torch::kFloat64).cpu();
    counter.add(pose_errors(pred, q.truth.translation, q.truth.rotation));
    const auto n = static_cast<double>(q.indices.size());
    rpe_sum += n * models::rpe_loss(pred, models::pack_pose12(q.truth.translation, q.truth.rotation)).item<double>();
  }
  // within (3), total, L_RPE sum: float64 holds the counts exactly.
  auto packed = torch::tensor({static_cast<double>(counter.within[0]), static_cast<double>(counter.within[1]),
                               static_cast<double>(counter.within[2]), static_cast<double>(counter.total), rpe_sum},
                              torch::kFloat64)
                    .to(device_);
  comm_.all_reduce(packed, launch::ReduceOp::kSum, "validation");
  packed = packed.cpu();
  const auto* v = packed.data_ptr<double>();
  AccuracyCounter all;
  for (int k = 0; k < 3; ++k) all.within[k] = static_cast<int64_t>(v[k]);
  all.total = static_cast<int64_t>(v[3]);
  ValidationPoint point;
  point.step = step;
  point.seq_len = seq_len_;
  point.episodes = static_cast<int64_t>(episodes_.size());
  point.queries = all.total;
  point.accuracy = all.percent();
  point.rpe_loss = all.total > 0 ? v[4] / static_cast<double>(all.total) : 0.0;
  return point;
}

std::function<ValidationPoint(int64_t step)> make_validation(const config::Config& config, LoadedModel model,
                                                             int64_t default_seq_len, const torch::Device& device,
                                                             launch::Communicator& comm) {
  if (config.validation.every_steps <= 0) return {};
  auto validation = std::make_shared<LiveValidation>(config, std::move(model), default_seq_len, device, comm);
  return [validation](int64_t step) { return (*validation)(step); };
}

}  // namespace chimera::trainer
