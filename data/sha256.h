#pragma once
// Streaming SHA-256 of the data hashes in manifests (OpenSSL's, which uses the CPU's SHA
// instructions: the writer hashes every frame on one thread, so a slow hash caps simulate).
// checkpoints/ has its own thin wrapper: DESIGN.md §3 lets neither folder depend on the other.
#include <cstddef>
#include <memory>
#include <string>

namespace chimera::data {

class Sha256 {
 public:
  Sha256();
  ~Sha256();
  Sha256(Sha256&&) noexcept;
  Sha256& operator=(Sha256&&) noexcept;

  void update(const void* data, size_t size);
  std::string hex_digest();  // finalizes; call once

  // Hex digest of a whole file (throws std::runtime_error naming the file if unreadable).
  static std::string of_file(const std::string& path);

 private:
  struct Context;
  std::unique_ptr<Context> context_;
};

}  // namespace chimera::data
