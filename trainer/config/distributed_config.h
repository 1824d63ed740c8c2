#pragma once
// Distributed settings (`distributed.*`).
// Each struct lists its fields once in `visit` (YAML read/write, overrides and
// key listing all reuse it) and checks itself in `validate`; cross-area checks
// live in Config::validate (config.cpp).
#include <cstdint>
#include <string>
#include <vector>

#include "trainer/config/validator.h"

namespace chimera::config {

struct DistributedConfig {
  std::string backend = "auto";  // auto | nccl | mpi
  double timeout_s = 600;
  double bucket_mb = 25;
  double first_bucket_mb = 1;

  template <class V>
  void visit(V& v) {
    v.field("backend", backend, "auto|nccl|mpi (auto: NCCL for CUDA tensors, MPI for CPU)");
    v.field("timeout_s", timeout_s, "abort every rank if a collective takes longer");
    v.field("bucket_mb", bucket_mb, "gradient bucket size");
    v.field("first_bucket_mb", first_bucket_mb, "size of the first (last-produced) bucket");
  }
  void validate(const Validator& c) const {
    c.one_of("backend", backend, {"auto", "nccl", "mpi"});
    c.positive("timeout_s", timeout_s);
    c.positive("bucket_mb", bucket_mb);
    c.positive("first_bucket_mb", first_bucket_mb);
  }
};

}  // namespace chimera::config
