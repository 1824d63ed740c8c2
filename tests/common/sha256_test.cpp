// The project's one SHA-256 (common/sha256.h): known vectors, streaming equals one shot, files.
#include "common/sha256.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <utility>

namespace chimera::common {
namespace {

constexpr const char* kEmpty = "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855";
constexpr const char* kAbc = "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad";

TEST(Sha256, KnownVectors) {
  EXPECT_EQ(Sha256::of_string(""), kEmpty);
  EXPECT_EQ(Sha256::of_string("abc"), kAbc);
  Sha256 streamed;  // fed in pieces, moved once on the way
  streamed.update("a", 1);
  Sha256 moved = std::move(streamed);
  moved.update("bc", 2);
  EXPECT_EQ(moved.hex_digest(), kAbc);
  EXPECT_THROW(moved.update("x", 1), std::logic_error);  // finalized
}

TEST(Sha256, FilesHashAsTheirBytesAndAMissingOneIsNamed) {
  const auto path = std::filesystem::temp_directory_path() / "chimera-sha256-test.bin";
  std::string bytes(3 << 20, '\0');  // several of the reader's 1 MiB blocks
  for (size_t i = 0; i < bytes.size(); ++i) bytes[i] = static_cast<char>(i * 131 % 251);
  std::ofstream(path, std::ios::binary) << bytes;
  EXPECT_EQ(Sha256::of_file(path), Sha256::of_string(bytes));
  std::filesystem::remove(path);
  try {
    Sha256::of_file(path);
    FAIL() << "no error for a missing file";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(path.string()), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace chimera::common
