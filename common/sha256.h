#pragma once
// Incremental SHA-256 (OpenSSL's, which uses the CPU's SHA instructions: the episode writer hashes
// every frame on one thread, so a slow hash would cap simulate). The one hash of the project: the
// data hashes in episode manifests, checkpoint files, cache shards.
#include <cstddef>
#include <filesystem>
#include <memory>
#include <string>

namespace chimera::common {

class Sha256 {
 public:
  Sha256();
  ~Sha256();
  Sha256(const Sha256&) = delete;
  Sha256& operator=(const Sha256&) = delete;
  Sha256(Sha256&&) noexcept;
  Sha256& operator=(Sha256&&) noexcept;

  void update(const void* data, size_t size);
  // Lower-case hex digest; the object cannot be updated afterwards.
  std::string hex_digest();

  static std::string of_bytes(const void* data, size_t size);
  static std::string of_string(const std::string& bytes) { return of_bytes(bytes.data(), bytes.size()); }
  // Streams the file (no full read into memory); throws std::runtime_error naming it.
  static std::string of_file(const std::filesystem::path& path);

 private:
  struct State;
  std::unique_ptr<State> state_;
};

}  // namespace chimera::common
