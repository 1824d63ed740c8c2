#pragma once
// Sizes of the student memories other than Kinaema (`model.student.<kind>.*`, Table 1's
// baselines; defaults = the paper's memory sizes, models/student_memory.h). Each struct lists
// its fields once in visit() and checks itself in validate(), both templates over the caller's
// visitor and validator, so the config tree embeds these structs as they are (no mirror of them
// in trainer/config/) and this header stays free of LibTorch and of the config library.
#include <cstdint>
#include <string>

namespace chimera::models {

struct GruMemoryOptions {
  int64_t hidden = 3072;  // H: the GRU hidden state is the memory

  template <class V>
  void visit(V& v) {
    v.field("hidden", hidden, "gru: hidden state width H (the memory: H values)");
  }
  template <class C>
  void validate(const C& c) const {
    c.positive("hidden", hidden);
  }
};

struct LruMemoryOptions {
  int64_t state = 1536;    // N complex state dimensions = 2N real values
  int64_t readout = 3072;  // width of the readout y = Re(C x) given to the decoder
  double r_min = 0.9;      // eigenvalue moduli |λ| drawn in the ring [r_min, r_max] at init
  double r_max = 0.999;
  double max_phase = 6.283185307179586;  // eigenvalue phases drawn in [0, max_phase]

  template <class V>
  void visit(V& v) {
    v.field("state", state, "lru: complex state dimensions N (the memory: 2N real values)");
    v.field("readout", readout, "lru: width of the readout Re(C x) the decoder attends to");
    v.field("r_min", r_min, "lru: smallest eigenvalue modulus at init (ring init)");
    v.field("r_max", r_max, "lru: largest eigenvalue modulus at init (< 1)");
    v.field("max_phase", max_phase, "lru: eigenvalue phases drawn in [0, max_phase] at init");
  }
  template <class C>
  void validate(const C& c) const {
    c.positive("state", state);
    c.positive("readout", readout);
    c.require(r_min >= 0.0 && r_min < 1.0, "r_min", "must be in [0, 1)", r_min);
    c.require(r_max > r_min && r_max < 1.0, "r_max", "must be in (model.student.lru.r_min, 1)", r_max);
    c.positive("max_phase", max_phase);
  }
};

struct XlstmMemoryOptions {
  int64_t heads = 4;
  int64_t head_dim = 768;            // d_k = d_v: each head's matrix memory C is head_dim x head_dim
  int64_t readout_queries = 20;      // learned queries per head that read C for the decoder
  std::string forget_gate = "sigmoid";  // sigmoid: f = sigmoid(f~) | exp: f = exp(f~)

  bool exp_forget() const { return forget_gate == "exp"; }

  template <class V>
  void visit(V& v) {
    v.field("heads", heads, "xlstm: mLSTM heads H");
    v.field("head_dim", head_dim, "xlstm: d_k = d_v per head (memory: H (d^2 + d + 1) values)");
    v.field("readout_queries", readout_queries, "xlstm: learned queries per head reading C for the decoder");
    v.field("forget_gate", forget_gate, "xlstm: sigmoid|exp forget gate");
  }
  template <class C>
  void validate(const C& c) const {
    c.positive("heads", heads);
    c.positive("head_dim", head_dim);
    c.positive("readout_queries", readout_queries);
    c.one_of("forget_gate", forget_gate, {"sigmoid", "exp"});
  }
};

struct MoogMemoryOptions {
  int64_t tokens = 1024;  // S memory tokens
  int64_t dim = 512;      // E token width
  int64_t heads = 8;
  int64_t layers = 1;  // predictor: pre-LN transformer blocks over the memory tokens
  double mlp_ratio = 4.0;

  template <class V>
  void visit(V& v) {
    v.field("tokens", tokens, "moog: memory tokens S");
    v.field("dim", dim, "moog: token width E");
    v.field("heads", heads, "moog: attention heads (predictor and corrector)");
    v.field("layers", layers, "moog: predictor transformer blocks");
    v.field("mlp_ratio", mlp_ratio, "moog: MLP hidden / dim");
  }
  template <class C>
  void validate(const C& c) const {
    c.positive("tokens", tokens);
    c.positive("dim", dim);
    c.positive("heads", heads);
    c.require(heads > 0 && dim % heads == 0, "heads", "must divide model.student.moog.dim", heads);
    c.positive("layers", layers);
    c.positive("mlp_ratio", mlp_ratio);
  }
};

struct EmaMemoryOptions {
  int64_t slots = 20;  // S, each slot with its own learned decay
  int64_t dim = 7680;  // E

  template <class V>
  void visit(V& v) {
    v.field("slots", slots, "ema: memory slots S, each with its own learned decay");
    v.field("dim", dim, "ema: slot width E");
  }
  template <class C>
  void validate(const C& c) const {
    c.positive("slots", slots);
    c.positive("dim", dim);
  }
};

}  // namespace chimera::models
