#include "models/memories/memory_factory.h"

#include <array>
#include <stdexcept>

#include "models/memories/kinaema.h"
#include "models/memories/ema_memory.h"
#include "models/memories/gru_memory.h"
#include "models/memories/lru_memory.h"
#include "models/memories/memory_kinds.h"
#include "models/memories/moog_memory.h"
#include "models/memories/xlstm_memory.h"

namespace chimera::models {
namespace {

// One row per kind: its config name, its name in reports, how to make it and its shape.
struct MemoryKind {
  std::string name;
  std::string display_name;
  std::shared_ptr<StudentMemoryImpl> (*make)(const StudentMemoryOptions&);
  StudentMemoryShape (*shape)(const StudentMemoryOptions&);
};

// Kinaema's constructor and shape_of take its KinaemaOptions, the base of StudentMemoryOptions.
template <class Impl>
MemoryKind kind(const char* name, const char* display_name) {
  return {name, display_name,
          [](const StudentMemoryOptions& o) -> std::shared_ptr<StudentMemoryImpl> { return std::make_shared<Impl>(o); },
          [](const StudentMemoryOptions& o) { return Impl::shape_of(o); }};
}

const std::array<MemoryKind, 6>& kinds_table() {
  static const std::array<MemoryKind, 6> table = {
      kind<KinaemaImpl>("kinaema", "Kinaema"), kind<MoogMemoryImpl>("moog", "MooG"),
      kind<LruMemoryImpl>("lru", "LRU"),       kind<EmaMemoryImpl>("ema", "EMA"),
      kind<XlstmMemoryImpl>("xlstm", "xLSTM"), kind<GruMemoryImpl>("gru", "GRU"),
  };
  return table;
}

const MemoryKind& find_kind(const std::string& name) {
  for (const auto& k : kinds_table()) {
    if (k.name == name) return k;
  }
  std::string list;
  for (const auto& k : kinds_table()) list += (list.empty() ? "" : "|") + k.name;
  throw std::invalid_argument("student memory kind '" + name + "' is not one of " + list);
}

}  // namespace

const std::vector<std::string>& student_memory_kinds() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> out;
    for (const auto& k : kinds_table()) out.push_back(k.name);
    return out;
  }();
  return names;
}

const std::string& student_memory_display_name(const std::string& kind) { return find_kind(kind).display_name; }

void check_student_memory_kind(const std::string& kind) { find_kind(kind); }

std::shared_ptr<StudentMemoryImpl> make_student_memory(const StudentMemoryOptions& o) { return find_kind(o.kind).make(o); }

StudentMemoryShape student_memory_shape(const StudentMemoryOptions& o) { return find_kind(o.kind).shape(o); }

}  // namespace chimera::models
