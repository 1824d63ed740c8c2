#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "common/sha256.h"
#include "data/episode_file.h"
#include "data/episode_writer.h"
#include "data/split_seeds.h"
#include "test_util.h"

namespace chimera::data {
namespace {

namespace fs = std::filesystem;
using testing::temp_dir;
using testing::tiny_options;

class EpisodeFileTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = temp_dir("file");
    path_ = dir_ + "/train.h5";
    simulate_split(tiny_options(path_));
  }
  static void TearDownTestSuite() { testing::remove_tree(dir_); }
  static std::string dir_, path_;
};
std::string EpisodeFileTest::dir_, EpisodeFileTest::path_;

// Expects a DataError whose message contains every fragment.
template <class F>
void expect_error(F f, std::initializer_list<std::string> fragments) {
  try {
    f();
    FAIL() << "no error";
  } catch (const DataError& e) {
    for (const auto& s : fragments) EXPECT_NE(std::string(e.what()).find(s), std::string::npos) << e.what();
  }
}

TEST_F(EpisodeFileTest, ReadsWhatWasWritten) {
  EpisodeFile f(path_);
  const auto& info = f.info();
  EXPECT_EQ(info.episodes, 3);
  EXPECT_EQ(info.length, 48);
  EXPECT_EQ(info.alt_per_episode, 8);
  EXPECT_EQ(info.image_size, 28);
  EXPECT_EQ(info.split, "train");
  EXPECT_DOUBLE_EQ(info.forward_m, 0.10);
  EXPECT_EQ(info.scene_seeds[2], scene_seed("train", 0, 2));
  const auto ep = simulate_episode(info.scene_seeds[1], tiny_options(path_).episode);
  auto rgb = f.read_rgb(1, 0, 48);
  ASSERT_EQ(rgb.sizes(), (std::vector<int64_t>{48, 28, 28, 3}));
  EXPECT_EQ(std::memcmp(rgb.data_ptr(), ep.rgb.data(), ep.rgb.size()), 0);
  EXPECT_TRUE(torch::equal(f.read_rgb_at(1, {5, 2}).select(0, 1), rgb[2]));
  EXPECT_EQ(std::memcmp(f.read_poses(1).data_ptr(), ep.pose.data(), ep.pose.size() * 4), 0);
  EXPECT_EQ(std::memcmp(f.read_alt_first_seen(1).data_ptr(), ep.alt_first_seen.data(), 8 * 4), 0);
  EXPECT_TRUE(fs::exists(path_ + ".manifest.json"));
  EXPECT_FALSE(fs::exists(path_ + ".tmp"));
}

// Uncompressed images are contiguous and read with pread at their offsets (data/direct_frames.h),
// gzip'd ones through HDF5: the same frames and views, in every order the loader asks for them, and
// what the simulator rendered.
TEST_F(EpisodeFileTest, DirectImageReadsEqualTheHdf5Path) {
  auto o = tiny_options(dir_ + "/gzip.h5");
  o.compression = 4;
  simulate_split(o);
  EpisodeFile direct(path_), hdf5(o.out);
  EXPECT_TRUE(direct.reads_images_directly());
  EXPECT_FALSE(hdf5.reads_images_directly());
  for (int64_t e = 0; e < direct.num_episodes(); ++e) {
    const auto ep = simulate_episode(direct.info().scene_seeds[e], tiny_options(path_).episode);
    const auto all = direct.read_rgb(e, 0, 48);
    EXPECT_EQ(std::memcmp(all.data_ptr(), ep.rgb.data(), ep.rgb.size()), 0) << "episode " << e;
    EXPECT_TRUE(torch::equal(all, hdf5.read_rgb(e, 0, 48))) << "episode " << e;
    EXPECT_TRUE(torch::equal(direct.read_rgb(e, 7, 13), hdf5.read_rgb(e, 7, 13))) << "episode " << e;
    EXPECT_EQ(direct.read_rgb(e, 3, 0).size(0), 0);
    for (auto* f : {&direct, &hdf5}) {  // into a slice of a bigger tensor, as the batch builder reads
      auto batch = torch::full({2, 13, all.size(1), all.size(2), 3}, 255, torch::kUInt8);
      f->read_rgb_into(e, 7, 13, batch[1]);
      EXPECT_TRUE(torch::equal(batch[1], all.narrow(0, 7, 13))) << f->path() << " episode " << e;
      EXPECT_EQ(batch[0].min().item<int>(), 255);  // nothing written outside the slice
      EXPECT_THROW(f->read_rgb_into(e, 7, 12, batch[1]), c10::Error);  // wrong shape
      EXPECT_THROW(f->read_rgb_into(e, 0, 13, batch.select(1, 0)), c10::Error);
    }
    const std::vector<int64_t> steps = {47, 0, 5, 6, 7, 5};  // out of order, repeated, a run of three
    EXPECT_TRUE(torch::equal(direct.read_rgb_at(e, steps), hdf5.read_rgb_at(e, steps))) << "episode " << e;
    const std::vector<int64_t> views = {7, 1, 2, 3, 0};
    const auto alt = direct.read_alt_rgb_at(e, views);
    EXPECT_TRUE(torch::equal(alt, hdf5.read_alt_rgb_at(e, views))) << "episode " << e;
    EXPECT_EQ(std::memcmp(alt[0].data_ptr(), ep.alt_rgb.data() + 7 * alt[0].numel(), alt[0].numel()), 0);
  }
}

TEST_F(EpisodeFileTest, SameSeedByteIdenticalFileWhateverTheThreads) {
  auto o = tiny_options(dir_ + "/again.h5");
  o.threads = 1;
  simulate_split(o);
  EXPECT_EQ(common::Sha256::of_file(path_), common::Sha256::of_file(o.out));
}

TEST_F(EpisodeFileTest, SplitsAreDisjoint) {
  std::set<int64_t> seen;
  for (const char* split : {"train", "val", "test"})
    for (int64_t seed : {0, 1})
      for (int64_t i : {0, 1, 999999}) {
        const int64_t s = scene_seed(split, seed, i);
        EXPECT_TRUE(seen.insert(s).second);
        EXPECT_EQ(split_of_seed(s), split);
      }
  auto o = tiny_options(dir_ + "/val.h5", "val", 1);
  simulate_split(o);
  EpisodeFile v(o.out);
  EXPECT_EQ(v.info().split, "val");
  EXPECT_GE(v.info().scene_seeds[0], kSplitStride);
}

TEST_F(EpisodeFileTest, BadInputsNameFileAndDataset) {
  expect_error([&] { EpisodeFile(dir_ + "/missing.h5").info(); }, {"missing.h5", "no such file"});
  {
    std::ofstream(dir_ + "/text.h5") << "not hdf5 at all";
  }
  expect_error([&] { EpisodeFile(dir_ + "/text.h5").info(); }, {"text.h5", "not an HDF5 file"});
  // Truncated: the first half of a real file.
  {
    std::ifstream in(path_, std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), {});
    std::ofstream(dir_ + "/cut.h5", std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  }
  expect_error([&] {
    EpisodeFile f(dir_ + "/cut.h5");
    f.info();
    for (int64_t e = 0; e < 3; ++e) f.read_rgb(e, 0, 48);
  }, {"cut.h5"});
}

// Copies the good file and edits it with the HDF5 C API.
std::string edited(const std::string& src, const std::string& dst, const std::function<void(hid_t)>& edit) {
  fs::copy_file(src, dst, fs::copy_options::overwrite_existing);
  std::lock_guard<std::mutex> lock(hdf5_mutex());
  hdf5_quiet();
  Hid f(H5Fopen(dst.c_str(), H5F_ACC_RDWR, H5P_DEFAULT));
  edit(f.get());
  return dst;
}

TEST_F(EpisodeFileTest, SchemaViolations) {
  auto p = edited(path_, dir_ + "/nods.h5", [](hid_t f) { H5Ldelete(f, "alt/first_seen", H5P_DEFAULT); });
  expect_error([&] { EpisodeFile(p).info(); }, {"nods.h5", "alt/first_seen", "missing dataset"});
  p = edited(path_, dir_ + "/ver.h5", [](hid_t f) { write_attr_int(f, "schema_version", 99, "x"); });
  expect_error([&] { EpisodeFile(p).info(); }, {"ver.h5", "unknown schema_version 99"});
  auto replace = [](hid_t f, const char* name, hid_t type, std::vector<hsize_t> dims) {
    H5Ldelete(f, name, H5P_DEFAULT);
    Hid space(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr));
    Hid ds(H5Dcreate2(f, name, type, space.get(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT));
  };
  p = edited(path_, dir_ + "/dtype.h5", [&](hid_t f) { replace(f, "frames/pose", H5T_IEEE_F64LE, {3, 48, 7}); });
  expect_error([&] { EpisodeFile(p).info(); }, {"dtype.h5", "frames/pose", "wrong dtype"});
  p = edited(path_, dir_ + "/shape.h5", [&](hid_t f) { replace(f, "frames/odometry", H5T_IEEE_F32LE, {3, 47, 7}); });
  expect_error([&] { EpisodeFile(p).info(); }, {"shape.h5", "frames/odometry", "wrong shape"});
  p = edited(path_, dir_ + "/len.h5", [&](hid_t f) {
    Hid ds(H5Dopen2(f, "episodes/length", H5P_DEFAULT));
    const int32_t lengths[3] = {48, 49, 48};
    H5Dwrite(ds.get(), H5T_NATIVE_INT32, H5S_ALL, H5S_ALL, H5P_DEFAULT, lengths);
  });
  expect_error([&] { EpisodeFile(p).info(); }, {"len.h5", "episodes/length[1] = 49"});
}

TEST_F(EpisodeFileTest, FailedSimulationLeavesNoCompleteFile) {
  auto o = tiny_options(dir_ + "/never.h5");
  o.episode.alt_radius_m = 1e-6;  // no alternative view can be placed: the simulation throws
  EXPECT_THROW(simulate_split(o), std::runtime_error);
  EXPECT_FALSE(fs::exists(o.out));
  EXPECT_FALSE(fs::exists(o.out + ".tmp"));
}

}  // namespace
}  // namespace chimera::data
