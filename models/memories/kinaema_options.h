#pragma once
// Sizes of the Kinaema memory (DESIGN.md §4; defaults = paper). Its own header so that
// models/student_memory.h (whose StudentMemoryOptions extends it) and models/memories/kinaema.h
// (whose KinaemaImpl implements StudentMemoryImpl) can both include it.
// KinaemaSizes lists its fields once in visit() and checks them in validate() (templates, as in
// memory_options.h): the config's `model.student.*` is these structs, not a mirror of them.
#include <cstdint>

namespace chimera::models {

struct KinaemaSizes {
  int64_t slots = 20;  // B
  int64_t dim = 3072;  // E
  int64_t layers = 3;
  int64_t heads = 24;
  double mlp_ratio = 4.0;
  int64_t gru_layers = 3;

  template <class V>
  void visit(V& v) {
    v.field("slots", slots, "kinaema: memory slots B");
    v.field("dim", dim, "kinaema: slot width E");
    v.field("layers", layers, "kinaema: self-attention layers over the slots");
    v.field("heads", heads, "kinaema: attention heads");
    v.field("mlp_ratio", mlp_ratio, "kinaema: MLP hidden / dim");
    v.field("gru_layers", gru_layers, "kinaema: stacked GRU cells of the shared gate");
  }
  template <class C>
  void validate(const C& c) const {
    c.positive("slots", slots);
    c.positive("dim", dim);
    c.positive("layers", layers);
    c.positive("heads", heads);
    c.require(heads > 0 && dim % heads == 0, "heads", "must divide model.student.dim", heads);
    c.positive("mlp_ratio", mlp_ratio);
    c.positive("gru_layers", gru_layers);
  }
};

struct KinaemaOptions : KinaemaSizes {
  int64_t obs_dim = 4160;  // õ_t's width, set from the observation encoder (not a config key)
};

}  // namespace chimera::models
