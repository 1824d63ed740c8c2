#include "trainer/fused_adamw.h"

#include <ATen/ops/_fused_adamw.h>
#include <torch/csrc/autograd/variable.h>

#include <map>
#include <optional>
#include <tuple>
#include <vector>

namespace chimera::trainer {
namespace {

// The parameters of one group that take one _fused_adamw_ call: same device, dtype and
// step count (the kernel reads the step as a tensor; one tensor serves them all).
struct FusedBatch {
  std::vector<torch::Tensor> params, grads, exp_avgs, exp_avg_sqs;
};
using BatchKey = std::tuple<c10::DeviceType, c10::DeviceIndex, c10::ScalarType, int64_t>;  // device, dtype, step after

}  // namespace

torch::Tensor FusedAdamW::step(LossClosure closure) {
  torch::Tensor loss;
  if (closure) {
    at::AutoGradMode enable_grad(true);
    loss = closure();
  }
  fused_step(std::nullopt);
  return loss;
}

void FusedAdamW::step_unless(const torch::Tensor& found_inf) { fused_step(found_inf); }

void FusedAdamW::undo_last_step() {
  for (auto* s : last_stepped_) s->step(s->step() - 1);
  last_stepped_.clear();
}

void FusedAdamW::fused_step(const std::optional<torch::Tensor>& found_inf) {
  torch::NoGradGuard no_grad;
  last_stepped_.clear();
  for (auto& group : param_groups()) {
    auto& options = static_cast<torch::optim::AdamWOptions&>(group.options());
    TORCH_CHECK(!options.amsgrad(), "FusedAdamW: amsgrad is not supported");
    std::map<BatchKey, FusedBatch> batches;
    for (auto& p : group.params()) {
      if (!p.grad().defined()) continue;
      TORCH_CHECK(!p.grad().is_sparse(), "FusedAdamW: sparse gradients are not supported");
      auto& slot = state()[p.unsafeGetTensorImpl()];
      if (!slot) {
        auto fresh = std::make_unique<torch::optim::AdamWParamState>();
        fresh->exp_avg(torch::zeros_like(p, at::MemoryFormat::Preserve));
        fresh->exp_avg_sq(torch::zeros_like(p, at::MemoryFormat::Preserve));
        slot = std::move(fresh);
      }
      auto& s = static_cast<torch::optim::AdamWParamState&>(*slot);
      s.step(s.step() + 1);
      last_stepped_.push_back(&s);
      auto& batch = batches[{p.device().type(), p.device().index(), p.scalar_type(), s.step()}];
      batch.params.push_back(p);
      batch.grads.push_back(p.grad());
      batch.exp_avgs.push_back(s.exp_avg());
      batch.exp_avg_sqs.push_back(s.exp_avg_sq());
    }
    const auto [beta1, beta2] = options.betas();
    for (auto& [key, batch] : batches) {
      const auto step = torch::full({}, static_cast<double>(std::get<3>(key)),
                                    batch.params.front().options().dtype(torch::kFloat32));
      const std::vector<torch::Tensor> steps(batch.params.size(), step);
      at::_fused_adamw_(batch.params, batch.grads, batch.exp_avgs, batch.exp_avg_sqs, /*max_exp_avg_sqs=*/{}, steps,
                        options.lr(), beta1, beta2, options.weight_decay(), options.eps(), /*amsgrad=*/false,
                        /*maximize=*/false, /*grad_scale=*/std::nullopt, found_inf);
      // _fused_adamw_ writes in place without bumping the version counters, unlike every other
      // in-place op: bump them, so that copies which follow the weights by version see the step.
      for (const auto& p : batch.params) torch::autograd::impl::bump_version(p);
    }
  }
}

}  // namespace chimera::trainer
