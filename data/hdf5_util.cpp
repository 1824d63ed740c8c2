#include "data/hdf5_util.h"

namespace chimera::data {

std::mutex& hdf5_mutex() {
  static std::mutex m;
  return m;
}

void hdf5_quiet() { H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr); }

void Hid::reset() {
  if (id_ >= 0 && H5Iis_valid(id_) > 0) H5Idec_ref(id_);
  id_ = H5I_INVALID_HID;
}

namespace {

void check(herr_t rc, const std::string& what, const std::string& where) {
  if (rc < 0) throw DataError(where + ": " + what + " failed");
}

void write_attr(hid_t obj, const std::string& name, hid_t type, const void* value, const std::string& where) {
  Hid space(H5Screate(H5S_SCALAR));
  if (H5Aexists(obj, name.c_str()) > 0) H5Adelete(obj, name.c_str());
  Hid attr(H5Acreate2(obj, name.c_str(), type, space.get(), H5P_DEFAULT, H5P_DEFAULT));
  if (!attr.valid()) throw DataError(where + ": cannot create attribute '" + name + "'");
  check(H5Awrite(attr.get(), type, value), "writing attribute '" + name + "'", where);
}

}  // namespace

void write_attr_string(hid_t obj, const std::string& name, const std::string& value, const std::string& where) {
  Hid type(H5Tcopy(H5T_C_S1));
  H5Tset_size(type.get(), H5T_VARIABLE);
  H5Tset_cset(type.get(), H5T_CSET_UTF8);
  const char* p = value.c_str();
  write_attr(obj, name, type.get(), &p, where);
}
void write_attr_int(hid_t obj, const std::string& name, int64_t value, const std::string& where) {
  write_attr(obj, name, H5T_NATIVE_INT64, &value, where);
}
void write_attr_double(hid_t obj, const std::string& name, double value, const std::string& where) {
  write_attr(obj, name, H5T_NATIVE_DOUBLE, &value, where);
}

bool has_attr(hid_t obj, const std::string& name) { return H5Aexists(obj, name.c_str()) > 0; }

namespace {

Hid open_attr(hid_t obj, const std::string& name) {
  if (!has_attr(obj, name)) return Hid();
  return Hid(H5Aopen(obj, name.c_str(), H5P_DEFAULT));
}

}  // namespace

bool read_attr_string(hid_t obj, const std::string& name, std::string& value, const std::string& where) {
  Hid attr = open_attr(obj, name);
  if (!attr.valid()) return false;
  Hid type(H5Aget_type(attr.get()));
  if (H5Tget_class(type.get()) != H5T_STRING) throw DataError(where + ": attribute '" + name + "' is not a string");
  if (H5Tis_variable_str(type.get()) > 0) {
    Hid mem(H5Tcopy(H5T_C_S1));
    H5Tset_size(mem.get(), H5T_VARIABLE);
    H5Tset_cset(mem.get(), H5Tget_cset(type.get()));
    char* p = nullptr;
    check(H5Aread(attr.get(), mem.get(), &p), "reading attribute '" + name + "'", where);
    value = p ? p : "";
    if (p) H5free_memory(p);
  } else {
    const size_t n = H5Tget_size(type.get());
    std::vector<char> buf(n + 1, 0);
    Hid mem(H5Tcopy(H5T_C_S1));
    H5Tset_size(mem.get(), n + 1);
    check(H5Aread(attr.get(), mem.get(), buf.data()), "reading attribute '" + name + "'", where);
    value = std::string(buf.data());
  }
  return true;
}

bool read_attr_int(hid_t obj, const std::string& name, int64_t& value, const std::string& where) {
  Hid attr = open_attr(obj, name);
  if (!attr.valid()) return false;
  Hid type(H5Aget_type(attr.get()));
  if (H5Tget_class(type.get()) != H5T_INTEGER)
    throw DataError(where + ": attribute '" + name + "' is not an integer");
  check(H5Aread(attr.get(), H5T_NATIVE_INT64, &value), "reading attribute '" + name + "'", where);
  return true;
}

bool read_attr_double(hid_t obj, const std::string& name, double& value, const std::string& where) {
  Hid attr = open_attr(obj, name);
  if (!attr.valid()) return false;
  Hid type(H5Aget_type(attr.get()));
  const auto cls = H5Tget_class(type.get());
  if (cls != H5T_FLOAT && cls != H5T_INTEGER) throw DataError(where + ": attribute '" + name + "' is not a number");
  check(H5Aread(attr.get(), H5T_NATIVE_DOUBLE, &value), "reading attribute '" + name + "'", where);
  return true;
}

}  // namespace chimera::data
