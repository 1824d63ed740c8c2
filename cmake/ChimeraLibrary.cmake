# chimera_add_library(<name> [SOURCES <files...>] DEPS <targets...> [EXCLUDE <regexes...>]): a
# static library made of SOURCES, or else of every .cpp in the calling folder and its subfolders
# but those matching EXCLUDE (new files are picked up at the next build), with the shared
# LibTorch precompiled header.
function(chimera_add_library name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS;EXCLUDE" ${ARGN})
  if(ARG_SOURCES)
    set(sources ${ARG_SOURCES})
  else()
    file(GLOB_RECURSE sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
  endif()
  foreach(pattern ${ARG_EXCLUDE})
    list(FILTER sources EXCLUDE REGEX "${pattern}")
  endforeach()
  add_library(${name} STATIC ${sources})
  target_link_libraries(${name} PUBLIC chimera_base ${ARG_DEPS})
  chimera_use_pch(${name})
endfunction()
