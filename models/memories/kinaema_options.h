#pragma once
// Sizes of the Kinaema memory (DESIGN.md §4; defaults = paper). Its own header so that
// models/student_memory.h (whose StudentMemoryOptions extends it) and models/memories/kinaema.h
// (whose KinaemaImpl implements StudentMemoryImpl) can both include it.
#include <cstdint>

namespace chimera::models {

struct KinaemaOptions {
  int64_t obs_dim = 4160;
  int64_t slots = 20;  // B
  int64_t dim = 3072;  // E
  int64_t layers = 3;
  int64_t heads = 24;
  double mlp_ratio = 4.0;
  int64_t gru_layers = 3;
};

}  // namespace chimera::models
