# chimera_add_library(<name> DEPS <targets...>): a static library made of every
# .cpp in the calling folder and its subfolders (new files are picked up at the
# next build), with the shared LibTorch precompiled header.
function(chimera_add_library name)
  cmake_parse_arguments(ARG "" "" "DEPS;EXCLUDE" ${ARGN})
  file(GLOB_RECURSE sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
  foreach(pattern ${ARG_EXCLUDE})
    list(FILTER sources EXCLUDE REGEX "${pattern}")
  endforeach()
  add_library(${name} STATIC ${sources})
  target_link_libraries(${name} PUBLIC chimera_base ${ARG_DEPS})
  chimera_use_pch(${name})
endfunction()
