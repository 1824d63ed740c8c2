#include "models/memories/memory_factory.h"

#include "models/kinaema.h"
#include "models/memories/ema_memory.h"
#include "models/memories/gru_memory.h"
#include "models/memories/lru_memory.h"
#include "models/memories/moog_memory.h"
#include "models/memories/xlstm_memory.h"

namespace chimera::models {

std::shared_ptr<StudentMemoryImpl> make_student_memory(const StudentMemoryOptions& o) {
  check_student_memory_kind(o.kind);
  if (o.kind == "gru") return std::make_shared<GruMemoryImpl>(o);
  if (o.kind == "lru") return std::make_shared<LruMemoryImpl>(o);
  if (o.kind == "xlstm") return std::make_shared<XlstmMemoryImpl>(o);
  if (o.kind == "moog") return std::make_shared<MoogMemoryImpl>(o);
  if (o.kind == "ema") return std::make_shared<EmaMemoryImpl>(o);
  return std::make_shared<KinaemaImpl>(static_cast<const KinaemaOptions&>(o));
}

StudentMemoryShape student_memory_shape(const StudentMemoryOptions& o) {
  check_student_memory_kind(o.kind);
  if (o.kind == "gru") return GruMemoryImpl::shape_of(o);
  if (o.kind == "lru") return LruMemoryImpl::shape_of(o);
  if (o.kind == "xlstm") return XlstmMemoryImpl::shape_of(o);
  if (o.kind == "moog") return MoogMemoryImpl::shape_of(o);
  if (o.kind == "ema") return EmaMemoryImpl::shape_of(o);
  return KinaemaImpl::shape_of(o);
}

}  // namespace chimera::models
