#include "trainer/cache/chunk_file.h"

#include <torch/torch.h>

#include <cstdio>
#include <cstring>

#include "checkpoints/durable_file.h"
#include "common/sha256.h"
#include "trainer/cache/cache_error.h"

namespace chimera::trainer::cache {
namespace {

constexpr char kMagic[8] = {'C', 'H', 'M', 'C', 'H', 'N', 'K', '1'};
constexpr size_t kHeader = 8 + 6 * 8;
constexpr size_t kDigest = 64;

void put(std::string& out, int64_t value) { out.append(reinterpret_cast<const char*>(&value), sizeof(value)); }

int64_t take(const std::string& in, size_t& at) {
  int64_t value;
  std::memcpy(&value, in.data() + at, sizeof(value));
  at += sizeof(value);
  return value;
}

int64_t dtype_code(TargetDtype dtype) { return static_cast<int64_t>(dtype); }

}  // namespace

std::filesystem::path chunk_path(const std::filesystem::path& rank_dir, int64_t chunk) {
  char name[32];
  std::snprintf(name, sizeof(name), "chunk-%06lld.bin", static_cast<long long>(chunk));
  return rank_dir / name;
}

void write_chunk(const std::filesystem::path& path, const TargetRows& rows, TargetDtype dtype) {
  const torch::Tensor t = rows.targets.contiguous();
  TORCH_CHECK(t.scalar_type() == torch_dtype(dtype) && t.dim() == 3 && t.size(0) == rows.rows(),
              "write_chunk: targets do not match the rows");
  std::string body(kMagic, sizeof(kMagic));
  put(body, rows.rows());
  put(body, rows.num_episodes());
  put(body, t.size(1));
  put(body, t.size(2));
  put(body, dtype_code(dtype));
  put(body, 0);  // reserved
  body.append(reinterpret_cast<const char*>(rows.index.data()), rows.index.size() * 8);
  body.append(reinterpret_cast<const char*>(rows.episodes.data()), rows.episodes.size() * 8);
  body.append(static_cast<const char*>(t.data_ptr()), t.numel() * t.element_size());
  body += common::Sha256::of_string(body);
  checkpoints::durable::replace_file(path, body);
}

std::optional<TargetRows> read_chunk(const std::filesystem::path& path, TargetDtype dtype, int64_t slots,
                                     int64_t dim, std::string* problem) {
  auto fail = [&](const std::string& why) -> std::optional<TargetRows> {
    if (problem) *problem = path.string() + ": " + why;
    return std::nullopt;
  };
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) return fail("missing");
  std::string bytes;
  try {
    bytes = checkpoints::durable::read_file(path);
  } catch (const std::exception& e) {
    return fail(e.what());
  }
  if (bytes.size() < kHeader + kDigest || std::memcmp(bytes.data(), kMagic, sizeof(kMagic)) != 0) {
    return fail("not a chunk file (truncated?)");
  }
  const std::string body = bytes.substr(0, bytes.size() - kDigest);
  if (common::Sha256::of_string(body) != bytes.substr(bytes.size() - kDigest)) return fail("sha256 mismatch");
  size_t at = sizeof(kMagic);
  const int64_t rows = take(body, at), episodes = take(body, at), s = take(body, at), e = take(body, at);
  const int64_t code = take(body, at);
  take(body, at);
  if (code != dtype_code(dtype) || s != slots || e != dim) {
    throw CacheError(path.string() + ": chunk of dtype code " + std::to_string(code) + " shape (" +
                     std::to_string(s) + ", " + std::to_string(e) + "), this build wants " + dtype_name(dtype) +
                     " (" + std::to_string(slots) + ", " + std::to_string(dim) + ")");
  }
  const size_t payload = static_cast<size_t>(rows * s * e * dtype_bytes(dtype));
  if (body.size() != kHeader + static_cast<size_t>(2 * rows + 2 * episodes) * 8 + payload) {
    return fail("size does not match its header");
  }
  TargetRows out;
  out.index.resize(2 * rows);
  std::memcpy(out.index.data(), body.data() + at, out.index.size() * 8);
  at += out.index.size() * 8;
  out.episodes.resize(2 * episodes);
  std::memcpy(out.episodes.data(), body.data() + at, out.episodes.size() * 8);
  at += out.episodes.size() * 8;
  out.targets = torch::empty({rows, s, e}, torch::TensorOptions().dtype(torch_dtype(dtype)));
  std::memcpy(out.targets.data_ptr(), body.data() + at, payload);
  return out;
}

}  // namespace chimera::trainer::cache
