#pragma once
// Names and HDF5 types of a cache shard (trainer/cache/FORMAT.md).
#include <hdf5.h>

#include "data/hdf5_util.h"
#include "trainer/cache/target_dtype.h"

namespace chimera::trainer::cache {

inline constexpr const char* kTargetsDataset = "targets";    // (R, S, E) storage dtype
inline constexpr const char* kIndexDataset = "index";        // (R, 2) int64: episode, end
inline constexpr const char* kEpisodesDataset = "episodes";  // (N_r, 2) int64: episode, length
inline constexpr const char* kDtypeAttribute = "chimera_dtype";

// The file (and memory: bytes are copied as they are) type of the targets:
// IEEE float32 LE, IEEE float16 LE (built from float32 with H5Tset_fields, which
// h5py reads as '<f2'), or uint16 LE holding bfloat16 bit patterns. Caller closes.
data::Hid target_h5_type(TargetDtype dtype);

}  // namespace chimera::trainer::cache
