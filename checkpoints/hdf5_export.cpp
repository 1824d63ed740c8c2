#include "checkpoints/hdf5_export.h"

#include <hdf5.h>

#include <algorithm>
#include <stdexcept>

#include "common/sha256.h"

namespace chimera::checkpoints {
namespace fs = std::filesystem;

namespace {

// Closes an HDF5 handle on scope exit.
struct Handle {
  hid_t id;
  herr_t (*close)(hid_t);
  Handle(hid_t i, herr_t (*c)(hid_t), const std::string& what) : id(i), close(c) {
    if (id < 0) throw std::runtime_error("HDF5: cannot " + what);
  }
  ~Handle() {
    if (id >= 0) close(id);
  }
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
};

void check(herr_t status, const std::string& what) {
  if (status < 0) throw std::runtime_error("HDF5: cannot " + what);
}

void attr_int(hid_t obj, const char* name, int64_t value) {
  Handle space(H5Screate(H5S_SCALAR), H5Sclose, "create a dataspace");
  Handle attr(H5Acreate2(obj, name, H5T_NATIVE_INT64, space.id, H5P_DEFAULT, H5P_DEFAULT), H5Aclose,
              std::string("create attribute ") + name);
  check(H5Awrite(attr.id, H5T_NATIVE_INT64, &value), std::string("write attribute ") + name);
}

// Variable-length UTF-8, as the episode files store strings (h5py reads them as str).
void attr_string(hid_t obj, const char* name, const std::string& value) {
  Handle type(H5Tcopy(H5T_C_S1), H5Tclose, "copy a string type");
  check(H5Tset_size(type.id, H5T_VARIABLE), "size a string type");
  check(H5Tset_cset(type.id, H5T_CSET_UTF8), "set UTF-8");
  Handle space(H5Screate(H5S_SCALAR), H5Sclose, "create a dataspace");
  Handle attr(H5Acreate2(obj, name, type.id, space.id, H5P_DEFAULT, H5P_DEFAULT), H5Aclose,
              std::string("create attribute ") + name);
  const char* text = value.c_str();
  check(H5Awrite(attr.id, type.id, &text), std::string("write attribute ") + name);
}

// The HDF5 memory type for a (converted) tensor.
hid_t h5_type(torch::ScalarType t) {
  switch (t) {
    case torch::kFloat32: return H5T_NATIVE_FLOAT;
    case torch::kFloat64: return H5T_NATIVE_DOUBLE;
    case torch::kInt64: return H5T_NATIVE_INT64;
    case torch::kInt32: return H5T_NATIVE_INT32;
    case torch::kInt16: return H5T_NATIVE_INT16;
    case torch::kInt8: return H5T_NATIVE_INT8;
    case torch::kUInt8: return H5T_NATIVE_UINT8;
    default: return -1;
  }
}

torch::Tensor exportable(const torch::Tensor& t) {
  switch (t.scalar_type()) {
    case torch::kFloat16:
    case torch::kBFloat16: return t.to(torch::kFloat32);
    case torch::kBool: return t.to(torch::kUInt8);
    default:
      if (h5_type(t.scalar_type()) < 0) {
        throw std::runtime_error(std::string("export: dtype ") + c10::toString(t.scalar_type()) + " has no HDF5 type");
      }
      return t;
  }
}

}  // namespace

int64_t export_hdf5(const Checkpoint& checkpoint, const fs::path& out) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);  // our messages instead of HDF5's stack dumps
  fs::path tmp = out;
  tmp += ".tmp";
  int64_t count = 0;
  {
    Handle file(H5Fcreate(tmp.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT), H5Fclose,
                "create " + tmp.string());
    const Manifest& m = checkpoint.manifest();
    attr_int(file.id, "step", m.step);
    attr_int(file.id, "epoch", m.epoch);
    attr_int(file.id, "world_size", m.world_size);
    attr_int(file.id, "format_version", m.format_version);
    attr_string(file.id, "config", m.config);
    attr_string(file.id, "source", checkpoint.dir().string());
    attr_string(file.id, "checkpoint_sha256", common::Sha256::of_file(checkpoint.dir() / "manifest.yaml"));
    attr_string(file.id, "chimera_version", CHIMERA_VERSION);  // the binary that exported
    for (const auto& module : m.modules) {
      Handle group(H5Gcreate2(file.id, module.name.c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose,
                   "create group " + module.name);
      for (const auto& [key, raw] : checkpoint.module_tensors(module.name)) {
        const torch::Tensor t = exportable(raw).contiguous();
        std::vector<hsize_t> dims(t.sizes().begin(), t.sizes().end());
        Handle space(t.dim() == 0 ? H5Screate(H5S_SCALAR) : H5Screate_simple(t.dim(), dims.data(), nullptr), H5Sclose,
                     "create a dataspace for " + key);
        const hid_t type = h5_type(t.scalar_type());
        const std::string where = module.name + "/" + key;
        Handle data(H5Dcreate2(group.id, key.c_str(), type, space.id, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Dclose,
                    "create dataset " + where);
        if (t.numel() > 0) check(H5Dwrite(data.id, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, t.data_ptr()), "write " + where);
        const bool is_buffer = std::find(module.buffers.begin(), module.buffers.end(), key) != module.buffers.end();
        attr_int(data.id, "buffer", is_buffer ? 1 : 0);
        attr_string(data.id, "torch_dtype", c10::toString(raw.scalar_type()));
        ++count;
      }
    }
    check(H5Fflush(file.id, H5F_SCOPE_GLOBAL), "flush " + tmp.string());
  }
  fs::rename(tmp, out);
  return count;
}

}  // namespace chimera::checkpoints
