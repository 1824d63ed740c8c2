#pragma once
// Small helpers over the HDF5 C API used by the episode writer and reader.
//
// Thread safety: HDF5 is not safe to call from several threads unless built
// thread-safe, and never fork-safe. Every HDF5 call in data/ is made while
// holding hdf5_mutex() (one process-wide lock), so readers may be shared by the
// loader threads; decoding, normalization and collation happen outside the lock.
// Handles are opened lazily by the process that reads: never fork after opening.
#include <hdf5.h>

#include <cstdint>
#include <mutex>
#include <stdexcept>
#include <string>
#include <vector>

namespace chimera::data {

// Errors in episode files: always name the file and, where there is one, the dataset.
class DataError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

std::mutex& hdf5_mutex();
// Turns off HDF5's own error-stack printing for the calling thread (HDF5 keeps it per
// thread in thread-safe builds); call with the lock held before any HDF5 call.
void hdf5_quiet();

// Owns one HDF5 identifier of any kind; closes it on destruction.
class Hid {
 public:
  Hid() = default;
  explicit Hid(hid_t id) : id_(id) {}
  Hid(const Hid&) = delete;
  Hid& operator=(const Hid&) = delete;
  Hid(Hid&& o) noexcept : id_(o.id_) { o.id_ = H5I_INVALID_HID; }
  Hid& operator=(Hid&& o) noexcept {
    if (this != &o) {
      reset();
      id_ = o.id_;
      o.id_ = H5I_INVALID_HID;
    }
    return *this;
  }
  ~Hid() { reset(); }
  void reset();
  hid_t get() const { return id_; }
  bool valid() const { return id_ >= 0; }

 private:
  hid_t id_ = H5I_INVALID_HID;
};

// Attribute helpers on an object (file, group or dataset). Writers throw DataError naming `where`.
void write_attr_string(hid_t obj, const std::string& name, const std::string& value, const std::string& where);
void write_attr_int(hid_t obj, const std::string& name, int64_t value, const std::string& where);
void write_attr_double(hid_t obj, const std::string& name, double value, const std::string& where);
bool has_attr(hid_t obj, const std::string& name);
// Readers: false when the attribute is missing; DataError when it has the wrong type.
bool read_attr_string(hid_t obj, const std::string& name, std::string& value, const std::string& where);
bool read_attr_int(hid_t obj, const std::string& name, int64_t& value, const std::string& where);
bool read_attr_double(hid_t obj, const std::string& name, double& value, const std::string& where);

}  // namespace chimera::data
