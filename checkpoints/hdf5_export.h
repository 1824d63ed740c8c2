#pragma once
// `chimera checkpoint export CKPT OUT.h5`: the model weights for analysis in Python.
// Layout: one group per module, one dataset per tensor named by its dotted module
// path (f["student/blocks.0.attn.qkv.weight"] in h5py). Floating tensors keep
// float32/float64; float16/bfloat16 become float32 (attribute `torch_dtype`
// keeps the original); integer and bool tensors keep their width. Root attributes:
// step, epoch, world_size, format_version, config (YAML text); each dataset has
// `buffer` (0/1). Written to OUT.tmp then renamed.
#include <filesystem>

#include "checkpoints/checkpoint.h"

namespace chimera::checkpoints {

// Returns the number of datasets written; throws std::runtime_error on HDF5 failure.
int64_t export_hdf5(const Checkpoint& checkpoint, const std::filesystem::path& out);

}  // namespace chimera::checkpoints
