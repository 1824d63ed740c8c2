// Chunk files (the builder's commits) and shards (HDF5): round trips for every
// dtype, damage detection, deterministic bytes, atomic publication.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "cache_fixtures.h"
#include "trainer/cache/cache_error.h"
#include "trainer/cache/chunk_file.h"
#include "trainer/cache/shard_reader.h"
#include "trainer/cache/shard_writer.h"

namespace chimera::trainer::cache {
namespace {

using testing::TempDir;

TargetRows some_rows(TargetDtype dtype, int64_t rows = 5, int64_t slots = 3, int64_t dim = 4) {
  TargetRows r;
  for (int64_t k = 0; k < rows; ++k) {
    r.index.push_back(k / 2);
    r.index.push_back(2 * (k % 2 + 1));
  }
  for (int64_t e = 0; e < (rows + 1) / 2; ++e) {
    r.episodes.push_back(e);
    r.episodes.push_back(30);
  }
  r.targets = encode_targets(torch::randn({rows, slots, dim}), dtype, "test");
  return r;
}

TEST(ChunkFile, RoundTripsEveryDtype) {
  TempDir tmp;
  for (auto dtype : {TargetDtype::kFloat32, TargetDtype::kFloat16, TargetDtype::kBFloat16}) {
    const auto rows = some_rows(dtype);
    const auto path = chunk_path(tmp.path(), static_cast<int64_t>(dtype));
    write_chunk(path, rows, dtype);
    EXPECT_FALSE(std::filesystem::exists(path.string() + ".tmp"));
    const auto back = read_chunk(path, dtype, 3, 4);
    ASSERT_TRUE(back);
    EXPECT_EQ(back->index, rows.index);
    EXPECT_EQ(back->episodes, rows.episodes);
    EXPECT_TRUE(torch::equal(back->targets, rows.targets));
  }
}

TEST(ChunkFile, DamagedOrTruncatedChunksAreNotTrusted) {
  TempDir tmp;
  const auto path = chunk_path(tmp.path(), 0);
  write_chunk(path, some_rows(TargetDtype::kFloat32), TargetDtype::kFloat32);
  std::string bytes = testing::read_bytes(path);
  std::string problem;

  std::string flipped = bytes;
  flipped[flipped.size() / 2] ^= 0x01;
  testing::write_bytes(path, flipped);
  EXPECT_FALSE(read_chunk(path, TargetDtype::kFloat32, 3, 4, &problem));
  EXPECT_NE(problem.find("sha256 mismatch"), std::string::npos) << problem;

  testing::write_bytes(path, bytes.substr(0, bytes.size() - 100));
  EXPECT_FALSE(read_chunk(path, TargetDtype::kFloat32, 3, 4, &problem));

  EXPECT_FALSE(read_chunk(chunk_path(tmp.path(), 9), TargetDtype::kFloat32, 3, 4, &problem));
  EXPECT_NE(problem.find("missing"), std::string::npos);

  testing::write_bytes(path, bytes);
  EXPECT_THROW(read_chunk(path, TargetDtype::kFloat16, 3, 4), CacheError);  // intact but of another build
  EXPECT_THROW(read_chunk(path, TargetDtype::kFloat32, 3, 5), CacheError);
}

void write_shard(const std::filesystem::path& path, const TargetRows& rows, TargetDtype dtype, int64_t compression) {
  // Two appends, as the builder merges chunk after chunk.
  TargetRows a, b;
  a.index.assign(rows.index.begin(), rows.index.begin() + 4);
  b.index.assign(rows.index.begin() + 4, rows.index.end());
  a.episodes = rows.episodes;
  a.targets = rows.targets.narrow(0, 0, 2).contiguous();
  b.targets = rows.targets.narrow(0, 2, rows.rows() - 2).contiguous();
  ShardWriter writer(path, rows.rows(), rows.num_episodes(), rows.targets.size(1), rows.targets.size(2), dtype,
                     compression, {{"format", "x"}}, {{"rank", 0}});
  writer.append(a);
  EXPECT_FALSE(std::filesystem::exists(path));  // published only by finish()
  writer.append(b);
  writer.finish();
  EXPECT_FALSE(std::filesystem::exists(path.string() + ".tmp"));
}

TEST(Shard, RoundTripsEveryDtypeInAnyRowOrder) {
  TempDir tmp;
  for (auto dtype : {TargetDtype::kFloat32, TargetDtype::kFloat16, TargetDtype::kBFloat16}) {
    for (int64_t compression : {0, 4}) {
      const auto rows = some_rows(dtype, 7);
      const auto path = tmp.path() / ("s" + dtype_name(dtype) + std::to_string(compression) + ".h5");
      write_shard(path, rows, dtype, compression);
      ShardReader reader(path, dtype, 3, 4);
      EXPECT_EQ(reader.rows(), 7);
      EXPECT_EQ(reader.index(), rows.index);
      EXPECT_EQ(reader.episodes(), rows.episodes);
      const std::vector<int64_t> order = {6, 0, 3, 3, 1};
      const auto got = reader.read_rows(order);
      EXPECT_TRUE(torch::equal(got, rows.targets.index_select(0, torch::tensor(order, torch::kInt64))));
    }
  }
}

TEST(Shard, SameRowsGiveTheSameBytes) {
  TempDir tmp;
  const auto rows = some_rows(TargetDtype::kFloat16, 7);
  write_shard(tmp.path() / "a.h5", rows, TargetDtype::kFloat16, 3);
  write_shard(tmp.path() / "b.h5", rows, TargetDtype::kFloat16, 3);
  EXPECT_EQ(testing::read_bytes(tmp.path() / "a.h5"), testing::read_bytes(tmp.path() / "b.h5"));
}

TEST(Shard, BytesDoNotDependOnHowRowsAreSplitOverAppends) {
  TempDir tmp;
  for (int64_t compression : {0, 5}) {
    const auto rows = some_rows(TargetDtype::kFloat32, 7);
    const auto a = tmp.path() / "one.h5", b = tmp.path() / "many.h5";
    {
      ShardWriter writer(a, 7, rows.num_episodes(), 3, 4, TargetDtype::kFloat32, compression, {}, {});
      writer.append(rows);
      writer.finish();
    }
    {
      ShardWriter writer(b, 7, rows.num_episodes(), 3, 4, TargetDtype::kFloat32, compression, {}, {});
      for (int64_t r = 0; r < 7; ++r) {
        TargetRows one;
        one.index = {rows.index[2 * r], rows.index[2 * r + 1]};
        if (r % 2 == 0) one.episodes = {rows.episodes[r], rows.episodes[r + 1]};
        one.targets = rows.targets.narrow(0, r, 1).contiguous();
        writer.append(one);
      }
      writer.finish();
    }
    EXPECT_EQ(testing::read_bytes(a), testing::read_bytes(b)) << "compression " << compression;
  }
}

TEST(Shard, AnUnfinishedWriterLeavesNothing) {
  TempDir tmp;
  const auto path = tmp.path() / "s.h5";
  {
    ShardWriter writer(path, 3, 1, 3, 4, TargetDtype::kFloat32, 0, {}, {});
  }
  EXPECT_FALSE(std::filesystem::exists(path));
  EXPECT_FALSE(std::filesystem::exists(path.string() + ".tmp"));
}

TEST(Shard, ReaderRefusesAnotherShapeDtypeOrATruncatedFile) {
  TempDir tmp;
  const auto rows = some_rows(TargetDtype::kFloat32, 7);
  const auto path = tmp.path() / "s.h5";
  write_shard(path, rows, TargetDtype::kFloat32, 0);
  EXPECT_THROW(ShardReader(path, TargetDtype::kFloat32, 3, 5), CacheError);
  EXPECT_THROW(ShardReader(path, TargetDtype::kFloat16, 3, 4), CacheError);
  const auto bytes = testing::read_bytes(path);
  testing::write_bytes(path, bytes.substr(0, bytes.size() / 2));
  try {
    ShardReader reader(path, TargetDtype::kFloat32, 3, 4);
    reader.read_rows({0, 1, 2, 3, 4, 5, 6});
    FAIL() << "a truncated shard was read";
  } catch (const CacheError& e) {
    EXPECT_NE(std::string(e.what()).find(path.string()), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace chimera::trainer::cache
