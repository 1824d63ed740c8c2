#pragma once
// The student memory kinds (`model.student.kind`) by name, in Table 1's order after Kinaema, and
// the names reports give them. One table in memory_factory.cpp makes, sizes and names every kind;
// this header is free of LibTorch so that the config can check a kind against it.
#include <string>
#include <vector>

namespace chimera::models {

const std::vector<std::string>& student_memory_kinds();
// "Kinaema", "MooG", "LRU", "EMA", "xLSTM", "GRU"; throws as check_student_memory_kind.
const std::string& student_memory_display_name(const std::string& kind);
// Throws std::invalid_argument naming the allowed kinds when `kind` is not one of them.
void check_student_memory_kind(const std::string& kind);

}  // namespace chimera::models
