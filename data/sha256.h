#pragma once
// Streaming SHA-256 (FIPS 180-4), used for the data hashes in manifests.
#include <cstddef>
#include <cstdint>
#include <string>

namespace chimera::data {

class Sha256 {
 public:
  Sha256();
  void update(const void* data, size_t size);
  std::string hex_digest();  // finalizes; call once

  // Hex digest of a whole file (throws std::runtime_error naming the file if unreadable).
  static std::string of_file(const std::string& path);

 private:
  void block(const uint8_t* p);
  uint32_t h_[8];
  uint8_t buffer_[64];
  size_t buffered_ = 0;
  uint64_t total_ = 0;
};

}  // namespace chimera::data
