#pragma once
// Validation during training: the live model scored on held-out episodes exactly as `chimera eval`
// scores a checkpoint of it (eval_model.h) — the first validation.episodes episodes of
// validation.data (default data.val), at T = validation.seq_len, the alternative views answerable
// from M_T — so the
// curve a run writes (trainer/eval/validation_curve.h) is the Table-1 measure along training.
// Collective: every rank calls it on its share of the episodes; counts and losses are summed over
// ranks, so every world size gives the same point.
#include <functional>
#include <memory>

#include "launch/communicator.h"
#include "trainer/config/config.h"
#include "trainer/eval/eval_model.h"
#include "trainer/eval/validation_curve.h"

namespace chimera::data {
class EpisodeDataset;
}

namespace chimera::trainer {

class LiveValidation {
 public:
  // `model` from live_teacher / live_student (shared weights). default_seq_len: the stage's longest
  // training T, used when validation.seq_len is 0. Opens the file and picks its episodes now, so
  // a file without episodes that long fails at the start of the run, naming it.
  LiveValidation(const config::Config& config, LoadedModel model, int64_t default_seq_len, const torch::Device& device,
                 launch::Communicator& comm);
  ~LiveValidation();

  // The point at optimizer step `step`. The caller puts the model in eval mode.
  ValidationPoint operator()(int64_t step);

 private:
  LoadedModel model_;
  torch::Device device_;
  launch::Communicator& comm_;
  std::shared_ptr<data::EpisodeDataset> dataset_;
  std::vector<int64_t> episodes_;
  int64_t seq_len_;
};

// TrainingSession::set_validation's function for a stage training `model` (live_teacher,
// live_student), or an empty one when validation.every_steps is 0.
std::function<ValidationPoint(int64_t step)> make_validation(const config::Config& config, LoadedModel model,
                                                             int64_t default_seq_len, const torch::Device& device,
                                                             launch::Communicator& comm);

}  // namespace chimera::trainer
