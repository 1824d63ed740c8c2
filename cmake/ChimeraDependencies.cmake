# Finds every third-party dependency and wraps it in a chimera_* interface
# target, so the folder CMakeLists only name what they use.

# --- LibTorch: a user's Torch_DIR, else the PyPI torch wheel of python3 ---------
# python3 renders the eval figures (matplotlib) and finds the torch wheel.
find_package(Python3 COMPONENTS Interpreter REQUIRED)
# The real interpreter behind a shim (pyenv), so children started by chimera
# get the same Python (and packages) whatever their PATH.
execute_process(COMMAND ${Python3_EXECUTABLE} -c "import sys; print(sys.executable)"
  OUTPUT_VARIABLE CHIMERA_PYTHON_EXECUTABLE OUTPUT_STRIP_TRAILING_WHITESPACE)
if(NOT Torch_DIR AND NOT DEFINED ENV{Torch_DIR})
  execute_process(
    COMMAND ${Python3_EXECUTABLE} -c "import torch; print(torch.utils.cmake_prefix_path)"
    OUTPUT_VARIABLE _torch_prefix OUTPUT_STRIP_TRAILING_WHITESPACE
    RESULT_VARIABLE _torch_rc ERROR_QUIET)
  if(NOT _torch_rc EQUAL 0)
    message(FATAL_ERROR "LibTorch not found: install the pinned wheel "
      "(python3 -m pip install torch==2.11.0) or pass -DTorch_DIR=/path/to/libtorch/share/cmake/Torch")
  endif()
  list(APPEND CMAKE_PREFIX_PATH ${_torch_prefix})
endif()
# The wheel's CUDA build needs the toolkit only to compile; say where nvcc is.
if(NOT CMAKE_CUDA_COMPILER AND EXISTS /usr/local/cuda/bin/nvcc)
  set(CMAKE_CUDA_COMPILER /usr/local/cuda/bin/nvcc)
endif()
if(NOT TORCH_CUDA_ARCH_LIST)
  set(TORCH_CUDA_ARCH_LIST "9.0" CACHE STRING "CUDA architectures (Hopper by default)")
endif()
find_package(Torch REQUIRED)

add_library(chimera_torch INTERFACE)
target_link_libraries(chimera_torch INTERFACE ${TORCH_LIBRARIES})
# LibTorch's own flags (ABI define) without its warnings.
separate_arguments(_torch_flags UNIX_COMMAND "${TORCH_CXX_FLAGS}")
target_compile_options(chimera_torch INTERFACE ${_torch_flags})

set(CHIMERA_HAS_CUDA OFF)
if(CHIMERA_USE_CUDA AND TARGET torch_cuda OR (CHIMERA_USE_CUDA AND "${TORCH_LIBRARIES}" MATCHES "cuda"))
  set(CHIMERA_HAS_CUDA ON)
endif()
message(STATUS "Chimera: LibTorch ${Torch_VERSION}, CUDA code paths: ${CHIMERA_HAS_CUDA}")

# --- NCCL (only with CUDA): system, CUDA toolkit, or the nvidia-nccl wheel -------
add_library(chimera_nccl INTERFACE)
if(CHIMERA_HAS_CUDA)
  execute_process(
    COMMAND ${Python3_EXECUTABLE} -c "import nvidia.nccl, os; print(list(nvidia.nccl.__path__)[0])"
    OUTPUT_VARIABLE _nccl_wheel OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
  find_path(NCCL_INCLUDE_DIR nccl.h HINTS ${NCCL_ROOT}/include ${_nccl_wheel}/include
    /usr/include /usr/local/cuda/include)
  find_library(NCCL_LIBRARY NAMES nccl libnccl.so.2 NAMES_PER_DIR HINTS ${NCCL_ROOT}/lib ${_nccl_wheel}/lib
    /usr/lib/x86_64-linux-gnu /usr/local/cuda/lib64)
  if(NOT NCCL_INCLUDE_DIR OR NOT NCCL_LIBRARY)
    message(FATAL_ERROR "LibTorch has CUDA but NCCL was not found; set NCCL_ROOT or -DCHIMERA_USE_CUDA=OFF")
  endif()
  message(STATUS "Chimera: NCCL ${NCCL_LIBRARY}")
  target_include_directories(chimera_nccl SYSTEM INTERFACE ${NCCL_INCLUDE_DIR})
  target_link_libraries(chimera_nccl INTERFACE ${NCCL_LIBRARY})
  target_compile_definitions(chimera_nccl INTERFACE CHIMERA_HAS_NCCL=1)
endif()

# --- MPI ---------------------------------------------------------------------
find_package(MPI REQUIRED COMPONENTS C)
add_library(chimera_mpi INTERFACE)
target_link_libraries(chimera_mpi INTERFACE MPI::MPI_C)

# --- HDF5 (C and C++ APIs) ----------------------------------------------------
find_package(HDF5 REQUIRED COMPONENTS C CXX)
add_library(chimera_hdf5 INTERFACE)
target_include_directories(chimera_hdf5 SYSTEM INTERFACE ${HDF5_INCLUDE_DIRS})
target_link_libraries(chimera_hdf5 INTERFACE ${HDF5_CXX_LIBRARIES} ${HDF5_C_LIBRARIES})
target_compile_definitions(chimera_hdf5 INTERFACE ${HDF5_DEFINITIONS})

# --- yaml-cpp (0.7 names its target yaml-cpp, 0.8 yaml-cpp::yaml-cpp) --------
find_package(yaml-cpp REQUIRED)
add_library(chimera_yaml INTERFACE)
if(TARGET yaml-cpp::yaml-cpp)
  target_link_libraries(chimera_yaml INTERFACE yaml-cpp::yaml-cpp)
else()
  target_link_libraries(chimera_yaml INTERFACE yaml-cpp)
endif()

# --- prometheus-cpp (pull exposer + push gateway) -----------------------------
find_package(prometheus-cpp CONFIG REQUIRED)
add_library(chimera_prometheus INTERFACE)
target_link_libraries(chimera_prometheus INTERFACE prometheus-cpp::pull prometheus-cpp::push
  prometheus-cpp::core)

# --- logging / formatting / CLI -----------------------------------------------
find_package(fmt REQUIRED)
find_package(spdlog REQUIRED)
find_package(CLI11 CONFIG REQUIRED)
find_package(Threads REQUIRED)
