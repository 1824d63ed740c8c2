#include "trainer/sampler_checkpoint.h"

#include "trainer/training_session.h"

namespace chimera::trainer {

namespace {
constexpr const char* kSamplerBlob = "sampler";
}  // namespace

data::SamplerState resume_with_sampler(TrainingSession& session) {
  auto checkpoint = session.resume();
  if (!checkpoint) return {};
  return data::SamplerState::from_string(checkpoint->rank_state(session.restore_rank()).blobs.at(kSamplerBlob));
}

void save_sampler(const data::BatchLoader& loader, checkpoints::SaveRequest& request) {
  request.rank_blobs[kSamplerBlob] = loader.state().to_string();
}

void save_sampler(const data::SamplerState& next, checkpoints::SaveRequest& request) {
  request.rank_blobs[kSamplerBlob] = next.to_string();
}

}  // namespace chimera::trainer
