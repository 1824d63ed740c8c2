cmake_minimum_required(VERSION 3.22)
project(chimera VERSION 0.1.0 LANGUAGES C CXX)

option(CHIMERA_BUILD_TESTS "Build the GoogleTest suite and register it with CTest" ON)
option(CHIMERA_USE_CUDA "Compile the CUDA/NCCL code paths when the LibTorch found has CUDA" ON)
option(CHIMERA_USE_PCH "Precompile the LibTorch headers (much faster builds on few cores)" ON)
option(CHIMERA_WERROR "Treat warnings as errors" OFF)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
# An installed chimera finds LibTorch, HDF5, prometheus-cpp... where it was linked against them.
set(CMAKE_INSTALL_RPATH_USE_LINK_PATH ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(ChimeraDependencies)
include(ChimeraLibrary)

# Warnings for our own code only (third-party headers are included as SYSTEM).
add_library(chimera_warnings INTERFACE)
target_compile_options(chimera_warnings INTERFACE -Wall -Wextra -Winvalid-pch
  $<$<BOOL:${CHIMERA_WERROR}>:-Werror>)

# Everything shared by every Chimera target: LibTorch, the CUDA switch, warnings.
add_library(chimera_base INTERFACE)
target_link_libraries(chimera_base INTERFACE chimera_torch chimera_warnings)
target_include_directories(chimera_base INTERFACE ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_definitions(chimera_base INTERFACE CHIMERA_VERSION="${PROJECT_VERSION}"
  CHIMERA_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}"
  CHIMERA_PYTHON="${CHIMERA_PYTHON_EXECUTABLE}"
  $<$<BOOL:${CHIMERA_HAS_CUDA}>:CHIMERA_HAS_CUDA=1>)

# One precompiled header for LibTorch, reused by every target (see cmake/pch.h).
add_library(chimera_pch STATIC cmake/pch.cpp)
target_link_libraries(chimera_pch PUBLIC chimera_base)
if(CHIMERA_USE_PCH)
  target_precompile_headers(chimera_pch PRIVATE cmake/pch.h)
endif()
function(chimera_use_pch target)
  if(CHIMERA_USE_PCH)
    target_precompile_headers(${target} REUSE_FROM chimera_pch)
  endif()
endfunction()

# Library targets, one per folder; dependencies point down DESIGN.md §3's table.
add_subdirectory(common)
add_subdirectory(models)
add_subdirectory(data)
add_subdirectory(checkpoints)
add_subdirectory(monitoring)
add_subdirectory(launch)
add_subdirectory(trainer)

# `cmake --install build --prefix P`: P/bin/chimera, and in P/share/chimera the files it reads,
# under their source-tree paths (common/resource_path.h finds them there).
install(TARGETS chimera RUNTIME DESTINATION bin)
install(DIRECTORY configs DESTINATION share/chimera)
install(FILES trainer/eval/plot_report.py DESTINATION share/chimera/trainer/eval)
install(DIRECTORY bench/reference DESTINATION share/chimera/bench FILES_MATCHING PATTERN "*.py")

if(CHIMERA_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
