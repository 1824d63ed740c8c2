#include "trainer/cache/shard_format.h"

namespace chimera::trainer::cache {

data::Hid target_h5_type(TargetDtype dtype) {
  switch (dtype) {
    case TargetDtype::kFloat32: return data::Hid(H5Tcopy(H5T_IEEE_F32LE));
    case TargetDtype::kBFloat16: return data::Hid(H5Tcopy(H5T_STD_U16LE));
    case TargetDtype::kFloat16: {
      data::Hid type(H5Tcopy(H5T_IEEE_F32LE));
      H5Tset_fields(type.get(), 15, 10, 5, 0, 10);
      H5Tset_size(type.get(), 2);
      H5Tset_ebias(type.get(), 15);
      return type;
    }
  }
  return data::Hid();
}

}  // namespace chimera::trainer::cache
