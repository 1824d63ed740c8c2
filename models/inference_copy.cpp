#include "models/inference_copy.h"

#include "models/memories/kinaema.h"
#include "models/transformer_block.h"
#include "models/vit.h"

namespace chimera::models {
namespace {

// Folds the LayerScale of the copy's transformer blocks (only those folded before, with
// `only_folded`) from the same-named blocks of `source`.
void fold_blocks(const StudentModel& copy, const StudentModel& source, bool only_folded) {
  const auto sources = source->named_modules();
  for (const auto& item : copy->named_modules()) {
    auto block = std::dynamic_pointer_cast<TransformerBlockImpl>(item.value());
    if (!block || (only_folded && !block->layer_scale_folded())) continue;
    const auto* found = sources.find(item.key());
    auto from = found ? std::dynamic_pointer_cast<TransformerBlockImpl>(*found) : nullptr;
    TORCH_CHECK(from, "inference copy: no transformer block ", item.key(), " in the source");
    block->fold_layer_scale_from(*from);
  }
}

// Every ViT of `model` (the observation and goal encoders).
std::vector<std::shared_ptr<ViTImpl>> vits_of(const StudentModel& model) {
  std::vector<std::shared_ptr<ViTImpl>> vits;
  for (const auto& module : model->modules(/*include_self=*/false))
    if (auto vit = std::dynamic_pointer_cast<ViTImpl>(module)) vits.push_back(vit);
  return vits;
}

}  // namespace

StudentModel inference_copy(const StudentModel& source, const torch::Device& device, torch::Dtype dtype) {
  torch::NoGradGuard no_grad;
  // source->options already holds the fields the constructor derives; building from them again
  // gives the same structure (the random init is overwritten just below).
  StudentModel copy(source->options);
  copy->to(device, dtype);
  copy->eval();
  fuse_memory_gate(copy);  // after to(): it keeps the views
  refresh_inference_copy(copy, source);
  fold_layer_scales(copy, source);
  for (const auto& vit : vits_of(copy)) vit->cache_resized_pos_embed();
  return copy;
}

void refresh_inference_copy(const StudentModel& copy, const StudentModel& source) {
  torch::NoGradGuard no_grad;
  auto dst = copy->named_parameters(/*recurse=*/true);
  const auto src = source->named_parameters(/*recurse=*/true);
  TORCH_CHECK(dst.size() == src.size(), "inference copy: ", dst.size(), " parameters vs ", src.size());
  for (const auto& item : src) {
    auto* target = dst.find(item.key());
    TORCH_CHECK(target, "inference copy: no parameter ", item.key());
    target->copy_(item.value());  // in place: views (fused gate) and captured graphs stay valid
  }
  auto dst_buffers = copy->named_buffers(/*recurse=*/true);
  for (const auto& item : source->named_buffers(/*recurse=*/true)) {
    auto* target = dst_buffers.find(item.key());
    TORCH_CHECK(target, "inference copy: no buffer ", item.key());
    target->copy_(item.value());
  }
  fold_blocks(copy, source, /*only_folded=*/true);  // the raw proj / fc2 values just copied, scaled again
  for (const auto& vit : vits_of(copy)) vit->refresh_resized_pos_embed();  // from the new pos_embed
}

void fold_layer_scales(const StudentModel& copy, const StudentModel& source) {
  fold_blocks(copy, source, /*only_folded=*/false);
}

void fuse_memory_gate(const StudentModel& model) {
  if (auto kinaema = std::dynamic_pointer_cast<KinaemaImpl>(model->memory_)) kinaema->gate_->fuse_hidden_weights();
}

}  // namespace chimera::models
