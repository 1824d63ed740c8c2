#pragma once
// A training stage's data-sampler position in its checkpoints, so that a resumed run trains on
// the batches the uninterrupted one would have.
#include "checkpoints/save_request.h"
#include "data/batch_loader.h"

namespace chimera::trainer {

class TrainingSession;

// Resumes the session (model, optimizer, RNG: checkpoint.resume) and returns
// where this rank's data sampler stood then ({} on a fresh start).
data::SamplerState resume_with_sampler(TrainingSession& session);

// Stores this rank's sampler position in a checkpoint, for resume_with_sampler.
void save_sampler(const data::BatchLoader& loader, checkpoints::SaveRequest& request);
// Same, for a stage that reads ahead: `next` is the position of the next batch it will train on.
void save_sampler(const data::SamplerState& next, checkpoints::SaveRequest& request);

}  // namespace chimera::trainer
