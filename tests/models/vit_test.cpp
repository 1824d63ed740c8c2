// ViT-S/14 in the DINOv2 layout: shapes, positional-embedding resize, weight loading, freezing.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

#include "models/model_stats.h"
#include "models/vit.h"
#include "models/vit_weights.h"

namespace chimera::models {
namespace {

ViTOptions tiny_vit() {
  ViTOptions o;
  o.embed_dim = 16;
  o.depth = 2;
  o.heads = 2;
  o.patch_size = 14;
  o.pos_grid = 4;
  o.image_size = 28;
  return o;
}

std::string temp_path(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("chimera_models_" + name + "_" + std::to_string(::getpid()) + ".pt")).string();
}

// The DINOv2 key list for a ViT of `depth` blocks, written out by hand.
std::vector<std::string> dinov2_keys(int depth) {
  std::vector<std::string> keys = {"cls_token", "pos_embed", "patch_embed.proj.weight", "patch_embed.proj.bias",
                                   "norm.weight", "norm.bias"};
  for (int i = 0; i < depth; ++i) {
    const std::string b = "blocks." + std::to_string(i) + ".";
    for (const char* k : {"norm1.weight", "norm1.bias", "attn.qkv.weight", "attn.qkv.bias", "attn.proj.weight",
                          "attn.proj.bias", "ls1.gamma", "norm2.weight", "norm2.bias", "mlp.fc1.weight", "mlp.fc1.bias",
                          "mlp.fc2.weight", "mlp.fc2.bias", "ls2.gamma"}) {
      keys.push_back(b + k);
    }
  }
  return keys;
}

TEST(ViT, TinyShapes) {
  torch::manual_seed(0);
  ViT vit(tiny_vit());
  auto images = torch::randn({3, 3, 28, 28});
  EXPECT_EQ(vit->forward(images).sizes(), (std::vector<int64_t>{3, 4, 16}));
  EXPECT_EQ(vit->forward_features(images).sizes(), (std::vector<int64_t>{3, 5, 16}));
  // Other input sizes work through the resized positional embedding.
  EXPECT_EQ(vit->forward(torch::randn({1, 3, 56, 42})).sizes(), (std::vector<int64_t>{1, 12, 16}));
  EXPECT_THROW(vit->forward(torch::randn({1, 3, 30, 28})), c10::Error);
}

TEST(ViT, ParameterNamesAreDinov2) {
  ViT vit(tiny_vit());
  auto own = module_state_dict(*vit);
  auto expected = dinov2_keys(2);
  EXPECT_EQ(own.size(), expected.size());
  for (const auto& key : expected) EXPECT_TRUE(own.count(key)) << key;
  ViTOptions with_mask = tiny_vit();
  with_mask.mask_token = true;
  EXPECT_TRUE(module_state_dict(*ViT(with_mask)).count("mask_token"));
}

TEST(ViT, PaperSizeParameterCount) {
  // ViT-S/14: patch_embed 384*3*14*14 + 384 = 226,176; cls 384; pos 1370*384 = 526,080;
  // block = norms 4*384 + qkv (384*1152 + 1152) + proj (384*384 + 384) + ls 2*384
  //         + fc1 (384*1536 + 1536) + fc2 (1536*384 + 384) = 1,775,232; x12 = 21,302,784; norm 768.
  ViT vit(ViTOptions{});
  EXPECT_EQ(vit->forward(torch::zeros({1, 3, 112, 112})).sizes(), (std::vector<int64_t>{1, 64, 384}));
  EXPECT_EQ(count_parameters(*vit), 226176 + 384 + 526080 + 21302784 + 768);  // 22,056,192
  ViTOptions with_mask;
  with_mask.mask_token = true;
  EXPECT_EQ(count_parameters(*ViT(with_mask)), 22056192 + 384);  // = DINOv2 ViT-S/14's 22,056,576
}

TEST(ViT, PosEmbedResizeKeepsConstantsAndIdentityGrid) {
  ViT vit(tiny_vit());
  {
    torch::NoGradGuard g;
    vit->pos_embed_.fill_(0.5);
  }
  // Same grid: returned as stored.
  EXPECT_TRUE(vit->resized_pos_embed(4, 4).equal(vit->pos_embed_));
  // Bicubic resize of a constant field is that constant.
  auto r = vit->resized_pos_embed(2, 3);
  EXPECT_EQ(r.sizes(), (std::vector<int64_t>{1, 7, 16}));
  EXPECT_TRUE(torch::allclose(r, torch::full_like(r, 0.5), 1e-5, 1e-5));
  // A linear ramp along x stays monotone along x after resizing.
  {
    torch::NoGradGuard g;
    auto grid = torch::arange(4, torch::kFloat).repeat({4}).view({16, 1}).expand({16, 16});
    vit->pos_embed_.narrow(1, 1, 16).copy_(grid.unsqueeze(0));
  }
  auto ramp = vit->resized_pos_embed(2, 2).narrow(1, 1, 4).select(2, 0).view({2, 2});
  EXPECT_LT(ramp[0][0].item<float>(), ramp[0][1].item<float>());
  EXPECT_NEAR(ramp[0][0].item<float>(), ramp[1][0].item<float>(), 1e-5);
}

TEST(ViT, MaskTokenReplacesMaskedPatches) {
  torch::manual_seed(1);
  ViTOptions o = tiny_vit();
  o.mask_token = true;
  ViT vit(o);
  auto a = torch::randn({1, 3, 28, 28});
  auto b = a.clone();
  b.narrow(2, 0, 14).narrow(3, 0, 14).add_(1.0);  // perturb patch 0 only
  auto mask = torch::tensor({1, 0, 0, 0}, torch::kBool).view({1, 4});
  EXPECT_TRUE(torch::allclose(vit->forward(a, mask), vit->forward(b, mask)));
  EXPECT_FALSE(torch::allclose(vit->forward(a), vit->forward(b)));
  ViT no_mask_token(tiny_vit());
  EXPECT_THROW(no_mask_token->forward(a, mask), c10::Error);
}

class ViTWeights : public ::testing::Test {
 protected:
  void TearDown() override { std::remove(path.c_str()); }
  // A state dict in DINOv2 naming made by the test, with recognisable values.
  StateDict make_dict(const ViTOptions& o) {
    torch::manual_seed(11);
    StateDict d;
    ViT shapes(o);
    auto own = module_state_dict(*shapes);
    for (const auto& key : dinov2_keys(static_cast<int>(o.depth))) d[key] = torch::randn(own.at(key).sizes()) * 0.1;
    d["mask_token"] = torch::zeros({1, o.embed_dim});  // DINOv2 files have one
    return d;
  }
  std::string path = temp_path("vit");
};

TEST_F(ViTWeights, LoadedWeightsReproduceOutputs) {
  const ViTOptions o = tiny_vit();
  StateDict d = make_dict(o);
  write_state_dict(d, path);
  // Reference: a ViT whose parameters are set from the dict by name.
  ViT reference(o);
  {
    torch::NoGradGuard g;
    for (auto& item : reference->named_parameters()) item.value().copy_(d.at(item.key()));
  }
  torch::manual_seed(99);  // a different random init
  ViT loaded(o);
  auto images = torch::randn({2, 3, 28, 28});
  EXPECT_FALSE(torch::allclose(loaded->forward(images), reference->forward(images)));
  loaded->load_weights(path);
  EXPECT_TRUE(torch::allclose(loaded->forward(images), reference->forward(images), 1e-6, 1e-6));
  EXPECT_TRUE(loaded->named_parameters()["blocks.1.ls1.gamma"].equal(d.at("blocks.1.ls1.gamma")));
  EXPECT_EQ(read_state_dict(path).size(), d.size());
}

TEST_F(ViTWeights, MissingKeyIsNamed) {
  const ViTOptions o = tiny_vit();
  StateDict d = make_dict(o);
  d.erase("blocks.1.attn.qkv.weight");
  write_state_dict(d, path);
  ViT vit(o);
  try {
    vit->load_weights(path);
    FAIL() << "expected an error";
  } catch (const std::runtime_error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("missing"), std::string::npos) << msg;
    EXPECT_NE(msg.find("blocks.1.attn.qkv.weight"), std::string::npos) << msg;
    EXPECT_NE(msg.find(path), std::string::npos) << msg;
  }
}

TEST_F(ViTWeights, WrongShapeAndUnexpectedKeysAreNamed) {
  const ViTOptions o = tiny_vit();
  StateDict d = make_dict(o);
  d["pos_embed"] = torch::zeros({1, 1 + 37 * 37, o.embed_dim});
  d["head.weight"] = torch::zeros({3});
  write_state_dict(d, path);
  ViT vit(o);
  try {
    vit->load_weights(path);
    FAIL() << "expected an error";
  } catch (const std::runtime_error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("mis-shaped keys: pos_embed"), std::string::npos) << msg;
    EXPECT_NE(msg.find("[1, 1370, 16]"), std::string::npos) << msg;
    EXPECT_NE(msg.find("unexpected keys: head.weight"), std::string::npos) << msg;
  }
}

TEST_F(ViTWeights, NotAStateDictFileIsAClearError) {
  {
    FILE* f = std::fopen(path.c_str(), "wb");
    std::fputs("not a zip", f);
    std::fclose(f);
  }
  ViT vit(tiny_vit());
  EXPECT_THROW(vit->load_weights(path), std::runtime_error);
  EXPECT_THROW(vit->load_weights(path + ".absent"), std::runtime_error);
}

TEST(ViT, FreezeSwitch) {
  torch::manual_seed(2);
  ViT vit(tiny_vit());
  vit->set_frozen(true);
  EXPECT_EQ(count_parameters(*vit, /*trainable_only=*/true), 0);
  auto y = vit->forward(torch::randn({1, 3, 28, 28}));
  EXPECT_FALSE(y.requires_grad());
  vit->set_frozen(false);
  EXPECT_EQ(count_parameters(*vit, true), count_parameters(*vit));
  vit->forward(torch::randn({1, 3, 28, 28})).sum().backward();
  EXPECT_TRUE(vit->patch_proj_->weight.grad().defined());
  EXPECT_GT(vit->blocks_->ptr(0)->named_parameters()["attn.qkv.weight"].grad().abs().sum().item<float>(), 0.0f);
}

}  // namespace
}  // namespace chimera::models

namespace chimera::models {
namespace {

// Interop with Python's torch.save / torch.load (skipped where python3 has no torch).
TEST_F(ViTWeights, PythonTorchSaveRoundTrip) {
  if (std::system("python3 -c 'import torch' > /dev/null 2>&1") != 0) GTEST_SKIP() << "python3 with torch not found";
  const ViTOptions o = tiny_vit();
  StateDict d = make_dict(o);
  write_state_dict(d, path);
  const std::string doubled = path + ".py.pt", ordered = path + ".od.pt";
  // Python reads our file and writes it back doubled, as a plain dict (the documented export)
  // and as an OrderedDict (what a bare model.state_dict() would give).
  const std::string cmd = "python3 -c \"import torch, collections; d = torch.load('" + path +
                          "', weights_only=False); d = {k: (2 * v).contiguous() for k, v in d.items()}; torch.save(d, '" + doubled +
                          "'); torch.save(collections.OrderedDict(d), '" + ordered + "')\"";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  ViT vit(o);
  vit->load_weights(doubled);
  EXPECT_TRUE(vit->named_parameters()["blocks.0.attn.qkv.weight"].equal(2 * d.at("blocks.0.attn.qkv.weight")));
  EXPECT_TRUE(vit->named_parameters()["pos_embed"].equal(2 * d.at("pos_embed")));
  try {
    read_state_dict(ordered);
    SUCCEED();  // a LibTorch that reads OrderedDicts is fine too
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(ordered), std::string::npos) << e.what();
  }
  std::remove(doubled.c_str());
  std::remove(ordered.c_str());
}

}  // namespace
}  // namespace chimera::models
