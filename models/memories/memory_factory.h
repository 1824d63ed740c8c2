#pragma once
// The student memory of `options.kind` (models/student_memory.h lists the kinds):
//   auto memory = make_student_memory(options);         // std::shared_ptr<StudentMemoryImpl>
//   auto shape = student_memory_shape(options);         // the same shapes, nothing allocated
#include <memory>

#include "models/student_memory.h"

namespace chimera::models {

std::shared_ptr<StudentMemoryImpl> make_student_memory(const StudentMemoryOptions& options);
StudentMemoryShape student_memory_shape(const StudentMemoryOptions& options);

}  // namespace chimera::models
