#include "trainer/sample_rng.h"

#include <ATen/CPUGeneratorImpl.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>

#include "data/rng.h"
#include "launch/communicator.h"
#include "launch/world.h"

namespace chimera::trainer {

torch::Tensor per_sample_patch_mask(const std::vector<int64_t>& episodes, int64_t queries, int64_t patches,
                                    double ratio, uint64_t seed, int64_t step) {
  const int64_t masked =
      std::clamp<int64_t>(static_cast<int64_t>(std::llround(ratio * static_cast<double>(patches))), 1, patches - 1);
  std::vector<torch::Tensor> masks;
  for (int64_t episode : episodes) {
    auto generator = at::make_generator<at::CPUGeneratorImpl>(
        data::mix_seed(seed, static_cast<uint64_t>(step), static_cast<uint64_t>(episode), 0x6d696dULL));
    const auto noise = torch::rand({queries, patches}, generator);
    // The `masked` lowest-noise patches: the rank of each patch's noise in its row.
    masks.push_back(noise.argsort(/*dim=*/1, /*descending=*/false).argsort(1, false) < masked);
  }
  return torch::stack(masks);
}

torch::Tensor per_sample_offsets(const std::vector<int64_t>& episodes, int64_t max_offset, uint64_t seed,
                                 int64_t step) {
  std::vector<int64_t> offsets;
  for (int64_t episode : episodes) {
    data::Rng rng(data::mix_seed(seed, static_cast<uint64_t>(step), static_cast<uint64_t>(episode), 0x7473ULL));
    offsets.push_back(max_offset > 0 ? rng.uniform_int(0, max_offset) : 0);
  }
  return torch::tensor(offsets, torch::kLong);
}

torch::Tensor per_sample_log_uniform(const std::vector<int64_t>& episodes, double max_factor, uint64_t seed,
                                     int64_t step) {
  const double span = std::log(max_factor);
  std::vector<float> factors;
  for (int64_t episode : episodes) {
    data::Rng rng(data::mix_seed(seed, static_cast<uint64_t>(step), static_cast<uint64_t>(episode), 0x7363ULL));
    factors.push_back(static_cast<float>(std::exp(rng.uniform(-span, span))));
  }
  return torch::tensor(factors, torch::kFloat32);
}

torch::Tensor per_sample_frame_mask(const std::vector<int64_t>& episodes, int64_t frames, double p, uint64_t seed,
                                    int64_t step) {
  std::vector<torch::Tensor> rows;
  for (int64_t episode : episodes) {
    auto generator = at::make_generator<at::CPUGeneratorImpl>(
        data::mix_seed(seed, static_cast<uint64_t>(step), static_cast<uint64_t>(episode), 0x6f646fULL));
    rows.push_back(torch::rand({frames}, generator) < p);
  }
  return torch::stack(rows);
}

std::vector<double> global_mean_scales(const std::vector<torch::Tensor>& valid, launch::Communicator& comm) {
  std::vector<double> local;
  for (const auto& v : valid) local.push_back(v.sum().item<double>());  // host tensors: no device sync
  auto total = torch::tensor(local, torch::kFloat64);
  if (comm.size() > 1 && !local.empty()) {
    // One all-reduce for every query set of the step (not one per segment).
    // NCCL takes device tensors only (the masks come from the loader on the host).
    if (comm.device_type() == torch::kCUDA) total = total.to(launch::World::get().device());
    comm.all_reduce(total, launch::ReduceOp::kSum, "valid-queries");
    total = total.cpu();
  }
  total = total.contiguous();
  const double* global = total.data_ptr<double>();
  std::vector<double> scales;
  for (size_t i = 0; i < local.size(); ++i) scales.push_back(global[i] > 0 ? local[i] * comm.size() / global[i] : 0.0);
  return scales;
}

double global_mean_scale(const torch::Tensor& valid, launch::Communicator& comm) {
  return global_mean_scales({valid}, comm).front();
}

}  // namespace chimera::trainer
