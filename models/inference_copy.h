#pragma once
// A private copy of a student for inference (models/student_step_graph.h): same structure,
// parameter names and values, on `device` in `dtype` (bf16 on GPU: no per-step weight casts,
// every weight read once per step at half the bytes), eval mode, with the Kinaema gate's
// hidden products fused (models/gru_gate.h), every LayerScale folded into the linear before
// it (models/transformer_block.h: two kernels fewer per ViT block), and each ViT's positional
// embedding resized once to its grid (models/vit.h: no bicubic resize per step). The source
// (fp32 master weights) is untouched; refresh_inference_copy copies its current values in
// again, in place (a CUDA graph captured on the copy stays valid).
//   auto fast = inference_copy(student, torch::kCUDA, torch::kBFloat16);
#include <torch/torch.h>

#include "models/student_model.h"

namespace chimera::models {

StudentModel inference_copy(const StudentModel& source, const torch::Device& device, torch::Dtype dtype);
// copy <- source, parameter by parameter and buffer by buffer (names must match).
void refresh_inference_copy(const StudentModel& copy, const StudentModel& source);
// Folds each LayerScale of `copy` into the linear before it, from `source`'s values.
void fold_layer_scales(const StudentModel& copy, const StudentModel& source);
// Fuses the gate of a Kinaema memory (no-op for other memory kinds).
void fuse_memory_gate(const StudentModel& model);

}  // namespace chimera::models
