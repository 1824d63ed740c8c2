#include "trainer/optimizer.h"

namespace chimera::trainer {

std::unique_ptr<FusedAdamW> make_adamw(const std::vector<torch::Tensor>& decayed,
                                                const std::vector<torch::Tensor>& not_decayed,
                                                const config::OptimConfig& options) {
  auto base = torch::optim::AdamWOptions(options.lr)
                  .betas({options.beta1, options.beta2})
                  .eps(options.eps)
                  .weight_decay(options.weight_decay);
  std::vector<torch::optim::OptimizerParamGroup> groups;
  if (!decayed.empty()) groups.emplace_back(decayed, std::make_unique<torch::optim::AdamWOptions>(base));
  if (!not_decayed.empty()) {
    auto no_decay = base;
    no_decay.weight_decay(0.0);
    groups.emplace_back(not_decayed, std::make_unique<torch::optim::AdamWOptions>(no_decay));
  }
  return std::make_unique<FusedAdamW>(std::move(groups), base);
}

std::unique_ptr<FusedAdamW> make_adamw(torch::nn::Module& module, const config::OptimConfig& options) {
  std::vector<torch::Tensor> decayed, not_decayed;
  for (const auto& parameter : module.parameters(/*recurse=*/true)) {
    if (!parameter.requires_grad()) continue;
    (parameter.dim() >= 2 ? decayed : not_decayed).push_back(parameter);
  }
  return make_adamw(decayed, not_decayed, options);
}

}  // namespace chimera::trainer
