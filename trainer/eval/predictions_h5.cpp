#include "trainer/eval/predictions_h5.h"

#include <H5Cpp.h>
#include <torch/torch.h>

#include <array>
#include <filesystem>
#include <map>
#include <stdexcept>

namespace chimera::trainer {
namespace {

constexpr const char* kSchema = "chimera.predictions";
constexpr int kVersion = 1;

struct Column {
  const char* name;
  hsize_t width;  // 0 = 1-D dataset (N,), else (N, width)
  H5::PredType type;
};
// Order fixes the file layout; keep in sync with the header's schema.
const std::array<Column, 11>& columns() {
  static const std::array<Column, 11> cols = {{
      {"model", 0, H5::PredType::NATIVE_INT32},
      {"episode", 0, H5::PredType::NATIVE_INT64},
      {"seq_len", 0, H5::PredType::NATIVE_INT64},
      {"memory_step", 0, H5::PredType::NATIVE_INT64},
      {"query_step", 0, H5::PredType::NATIVE_INT64},
      {"pred_translation", 3, H5::PredType::NATIVE_FLOAT},
      {"pred_rotation", 9, H5::PredType::NATIVE_FLOAT},
      {"true_translation", 3, H5::PredType::NATIVE_FLOAT},
      {"true_rotation", 9, H5::PredType::NATIVE_FLOAT},
      {"translation_error_m", 0, H5::PredType::NATIVE_FLOAT},
      {"rotation_error_deg", 0, H5::PredType::NATIVE_FLOAT},
  }};
  return cols;
}

void write_string_attr(H5::H5Object& obj, const char* name, const std::string& value) {
  H5::StrType type(H5::PredType::C_S1, H5T_VARIABLE);
  auto attr = obj.createAttribute(name, type, H5::DataSpace(H5S_SCALAR));
  attr.write(type, value);
}

// A 1-D array of variable-length strings (h5py: f[name].asstr()[:]).
void write_string_dataset(H5::H5File& file, const char* name, const std::vector<std::string>& values) {
  H5::StrType type(H5::PredType::C_S1, H5T_VARIABLE);
  const hsize_t n = values.size();
  H5::DataSpace space(1, &n);
  auto ds = file.createDataSet(name, type, space);
  std::vector<const char*> ptrs;
  for (const auto& v : values) ptrs.push_back(v.c_str());
  ds.write(ptrs.data(), type);
}

}  // namespace

struct PredictionsWriter::Impl {
  H5::H5File file;
  std::map<std::string, H5::DataSet> sets;
};

PredictionsWriter::PredictionsWriter(const std::string& path, std::vector<std::string> model_names,
                                     int64_t chunk_rows)
    : impl_(std::make_unique<Impl>()), path_(path), num_models_(static_cast<int64_t>(model_names.size())) {
  if (model_names.empty()) throw std::invalid_argument(path + ": predictions need at least one model name");
  if (chunk_rows <= 0) throw std::invalid_argument(path + ": chunk_rows must be positive");
  try {
    H5::Exception::dontPrint();
    impl_->file = H5::H5File(path + ".tmp", H5F_ACC_TRUNC);  // renamed onto `path` by a successful close()
    write_string_attr(impl_->file, "schema", kSchema);
    {
      auto attr = impl_->file.createAttribute("version", H5::PredType::NATIVE_INT32, H5::DataSpace(H5S_SCALAR));
      const int32_t v = kVersion;
      attr.write(H5::PredType::NATIVE_INT32, &v);
    }
    write_string_dataset(impl_->file, "model_names", model_names);
    for (const auto& c : columns()) {
      const int rank = c.width ? 2 : 1;
      const hsize_t dims[2] = {0, c.width};
      const hsize_t maxdims[2] = {H5S_UNLIMITED, c.width};
      const hsize_t chunk[2] = {static_cast<hsize_t>(chunk_rows), c.width};
      H5::DataSpace space(rank, dims, maxdims);
      H5::DSetCreatPropList props;
      props.setChunk(rank, chunk);
      impl_->sets[c.name] = impl_->file.createDataSet(c.name, c.type, space, props);
    }
  } catch (const H5::Exception& e) {
    abandon();
    throw std::runtime_error(path + ": cannot create predictions file: " + e.getDetailMsg());
  }
}

void PredictionsWriter::abandon() {
  // The HDF5 objects of a failed write cannot be closed (a full disk fails their flush), and the
  // C++ API prints a line for each when destroyed: they are left to the process's end instead.
  static_cast<void>(impl_.release());
  std::error_code ec;
  std::filesystem::remove(path_ + ".tmp", ec);
}

PredictionsWriter::~PredictionsWriter() {
  // Not closed: an error unwound past the writer, so the file is incomplete and goes.
  if (impl_) abandon();
}

void PredictionsWriter::close() {
  if (!impl_) return;
  try {
    impl_->file.flush(H5F_SCOPE_GLOBAL);
    impl_->sets.clear();
    impl_->file.close();
  } catch (const H5::Exception& e) {
    abandon();
    throw std::runtime_error(path_ + ": cannot close predictions file: " + e.getDetailMsg());
  }
  impl_.reset();
  std::filesystem::rename(path_ + ".tmp", path_);
}

void PredictionsWriter::set_provenance(const std::string& chimera_version,
                                       const std::vector<std::string>& checkpoint_sha256) {
  if (!impl_) throw std::runtime_error(path_ + ": predictions file already closed");
  if (static_cast<int64_t>(checkpoint_sha256.size()) != num_models_)
    throw std::invalid_argument(path_ + ": one checkpoint sha256 per model expected");
  try {
    write_string_attr(impl_->file, "chimera_version", chimera_version);
    write_string_dataset(impl_->file, "model_checkpoint_sha256", checkpoint_sha256);
  } catch (const H5::Exception& e) {
    throw std::runtime_error(path_ + ": cannot write provenance: " + e.getDetailMsg());
  }
}

void PredictionsWriter::append(int model_index, const PredictionBatch& b) {
  if (!impl_) throw std::runtime_error(path_ + ": predictions file already closed");
  if (model_index < 0 || model_index >= num_models_)
    throw std::invalid_argument(path_ + ": model index " + std::to_string(model_index) + " out of range");
  const int64_t n = b.pred12.size(0);
  TORCH_CHECK(b.pred12.dim() == 2 && b.pred12.size(1) == 12, path_, ": pred12 must be (N, 12)");
  auto ints = [&](const torch::Tensor& t, const char* what) {
    TORCH_CHECK(t.numel() == n, path_, ": ", what, " must have N = ", n, " values");
    return t.reshape({n}).to(torch::kCPU, torch::kInt64).contiguous();
  };
  auto floats = [&](const torch::Tensor& t, int64_t width, const char* what) {
    TORCH_CHECK(t.numel() == n * width, path_, ": ", what, " must have N*", width, " values");
    return t.reshape({n, width}).to(torch::kCPU, torch::kFloat32).contiguous();
  };
  const auto pred = floats(b.pred12, 12, "pred12");
  std::map<std::string, torch::Tensor> data = {
      {"model", torch::full({n}, model_index, torch::kInt32)},
      {"episode", ints(b.episode, "episode")},
      {"seq_len", ints(b.seq_len, "seq_len")},
      {"memory_step", ints(b.memory_step, "memory_step")},
      {"query_step", ints(b.query_step, "query_step")},
      {"pred_translation", pred.slice(1, 0, 3).contiguous()},
      {"pred_rotation", pred.slice(1, 3, 12).contiguous()},
      {"true_translation", floats(b.true_t, 3, "true_t")},
      {"true_rotation", floats(b.true_R, 9, "true_R")},
      {"translation_error_m", floats(b.errors.translation_m, 1, "translation errors").reshape({n})},
      {"rotation_error_deg", floats(b.errors.rotation_deg, 1, "rotation errors").reshape({n})},
  };
  if (n == 0) return;
  try {
    for (const auto& c : columns()) {
      auto& ds = impl_->sets.at(c.name);
      const int rank = c.width ? 2 : 1;
      const hsize_t new_dims[2] = {static_cast<hsize_t>(rows_ + n), c.width};
      ds.extend(new_dims);
      H5::DataSpace file_space = ds.getSpace();
      const hsize_t start[2] = {static_cast<hsize_t>(rows_), 0};
      const hsize_t count[2] = {static_cast<hsize_t>(n), c.width};
      file_space.selectHyperslab(H5S_SELECT_SET, count, start);
      H5::DataSpace mem_space(rank, count);
      ds.write(data.at(c.name).data_ptr(), c.type, mem_space, file_space);
    }
  } catch (const H5::Exception& e) {
    throw std::runtime_error(path_ + ": cannot append predictions: " + e.getDetailMsg());
  }
  rows_ += n;
}

namespace {

template <class T>
std::vector<T> read_column(H5::H5File& file, const Column& c, size_t rows) {
  auto ds = file.openDataSet(c.name);
  hsize_t dims[2] = {0, 0};
  const int rank = ds.getSpace().getSimpleExtentDims(dims);
  if (rank != (c.width ? 2 : 1) || dims[0] != rows || (c.width && dims[1] != c.width))
    throw std::invalid_argument(std::string("dataset '") + c.name + "' has an unexpected shape");
  std::vector<T> v(rows * (c.width ? c.width : 1));
  if (!v.empty()) ds.read(v.data(), c.type);
  return v;
}

}  // namespace

PredictionsTable read_predictions(const std::string& path) {
  try {
    H5::Exception::dontPrint();
    H5::H5File file(path, H5F_ACC_RDONLY);
    {
      auto attr = file.openAttribute("schema");
      std::string schema;
      attr.read(attr.getStrType(), schema);
      if (schema != kSchema) throw std::invalid_argument("schema is '" + schema + "', not " + kSchema);
    }
    PredictionsTable t;
    {
      auto ds = file.openDataSet("model_names");
      hsize_t n = 0;
      ds.getSpace().getSimpleExtentDims(&n);
      H5::StrType type(H5::PredType::C_S1, H5T_VARIABLE);
      std::vector<char*> ptrs(n);
      if (n) ds.read(ptrs.data(), type);
      for (auto* p : ptrs) t.model_names.emplace_back(p ? p : "");
      if (n) {
        auto space = ds.getSpace();
        H5Dvlen_reclaim(type.getId(), space.getId(), H5P_DEFAULT, ptrs.data());
      }
    }
    hsize_t rows = 0;
    file.openDataSet("model").getSpace().getSimpleExtentDims(&rows);
    const auto& c = columns();
    t.model = read_column<int32_t>(file, c[0], rows);
    t.episode = read_column<int64_t>(file, c[1], rows);
    t.seq_len = read_column<int64_t>(file, c[2], rows);
    t.memory_step = read_column<int64_t>(file, c[3], rows);
    t.query_step = read_column<int64_t>(file, c[4], rows);
    t.pred_translation = read_column<float>(file, c[5], rows);
    t.pred_rotation = read_column<float>(file, c[6], rows);
    t.true_translation = read_column<float>(file, c[7], rows);
    t.true_rotation = read_column<float>(file, c[8], rows);
    t.translation_error_m = read_column<float>(file, c[9], rows);
    t.rotation_error_deg = read_column<float>(file, c[10], rows);
    return t;
  } catch (const H5::Exception& e) {
    throw std::runtime_error(path + ": cannot read predictions: " + e.getDetailMsg());
  } catch (const std::invalid_argument& e) {
    throw std::runtime_error(path + ": invalid predictions file: " + e.what());
  }
}

}  // namespace chimera::trainer
