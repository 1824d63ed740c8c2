# The test suite: one GoogleTest executable per folder (tests/<folder>/*_test.cpp),
# each test registered with CTest; multi-rank tests under a real `mpirun`;
# Python tests (h5py, the CLI end to end) under pytest.
find_package(GTest REQUIRED)
include(GoogleTest)
find_package(Python3 COMPONENTS Interpreter REQUIRED)

set(CHIMERA_MPIEXEC ${MPIEXEC_EXECUTABLE})
# Tests run as root in CI containers: OpenMPI needs to be told that is fine.
set(CHIMERA_MPI_ENV OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
    OMPI_MCA_rmaps_base_oversubscribe=1 OMPI_MCA_btl=self,vader,tcp OMPI_MCA_btl_vader_single_copy_mechanism=none)

# chimera_add_test_folder(<folder> DEPS <libs>): tests/<folder>/*_test.cpp -> chimera_<folder>_tests.
function(chimera_add_test_folder folder)
  cmake_parse_arguments(ARG "" "" "DEPS" ${ARGN})
  file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${folder}/*_test.cpp)
  if(NOT sources)
    return()
  endif()
  set(target chimera_${folder}_tests)
  add_executable(${target} ${sources})
  target_link_libraries(${target} PRIVATE ${ARG_DEPS} GTest::gtest GTest::gtest_main)
  target_compile_definitions(${target} PRIVATE CHIMERA_BINARY="$<TARGET_FILE:chimera>"
    CHIMERA_MPIEXEC="${CHIMERA_MPIEXEC}")
  chimera_use_pch(${target})
  gtest_discover_tests(${target} DISCOVERY_MODE PRE_TEST DISCOVERY_TIMEOUT 60
    PROPERTIES ENVIRONMENT "${CHIMERA_MPI_ENV}" TIMEOUT 600)
endfunction()

chimera_add_test_folder(common DEPS chimera_common)
chimera_add_test_folder(models DEPS chimera_models)
chimera_add_test_folder(data DEPS chimera_data)
chimera_add_test_folder(checkpoints DEPS chimera_checkpoints)
chimera_add_test_folder(monitoring DEPS chimera_monitoring)
chimera_add_test_folder(launch DEPS chimera_launch)
chimera_add_test_folder(trainer DEPS chimera_bench chimera_trainer)
chimera_add_test_folder(cache DEPS chimera_bench chimera_trainer)

# chimera_add_mpi_test(<name> NP <n> TARGET <gtest exe> [FILTER <gtest filter>]):
# runs the given GoogleTest binary on n ranks under a real mpirun.
function(chimera_add_mpi_test name)
  cmake_parse_arguments(ARG "" "NP;TARGET;FILTER" "" ${ARGN})
  add_test(NAME ${name} COMMAND ${CHIMERA_MPIEXEC} --oversubscribe -np ${ARG_NP}
    $<TARGET_FILE:${ARG_TARGET}> --gtest_filter=${ARG_FILTER})
  set_tests_properties(${name} PROPERTIES ENVIRONMENT "${CHIMERA_MPI_ENV}" TIMEOUT 600
    LABELS mpi PROCESSORS ${ARG_NP})
endfunction()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/mpi_tests.cmake)
  include(${CMAKE_CURRENT_SOURCE_DIR}/mpi_tests.cmake)
endif()

# Python tests: every tests/python/test_*.py, one CTest entry per file.
file(GLOB py_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/python/test_*.py)
foreach(py ${py_tests})
  get_filename_component(stem ${py} NAME_WE)
  add_test(NAME py.${stem} COMMAND ${Python3_EXECUTABLE} -m pytest -q -x -p no:cacheprovider ${py})
  # One intra-op thread per process: ctest runs -j nproc files at once, each starting several
  # chimera processes (and mpirun ranks), and LibTorch's default of one thread per core in each
  # oversubscribed the machine many times over (a 21 s test took > 600 s beside the others).
  set_tests_properties(py.${stem} PROPERTIES TIMEOUT 900
    ENVIRONMENT "CHIMERA_BIN=$<TARGET_FILE:chimera>;CHIMERA_SOURCE_DIR=${PROJECT_SOURCE_DIR};OMP_NUM_THREADS=1;${CHIMERA_MPI_ENV}")
  # The one-node SLURM tests (test_slurm_jobs.py) run by default beside the others: they skip,
  # saying why, without slurmctld/slurmd/munge or root, and no longer depend on the machine
  # being idle (see the docstring there).
endforeach()
# Each of these runs multi-process pipelines on the whole machine (2-rank jobs, calibrated
# stages): side by side on 2 cores they starve each other past their waits (seen 2026-12-20:
# a requeued job still running after 150 s, a calibration measuring 0 student steps). The SLURM
# jobs run alone (they also timed out beside test_teacher_overfit; alone they pass in ~200 s);
# the repro pipeline never beside them.
set_tests_properties(py.test_slurm_jobs py.test_repro_script PROPERTIES RESOURCE_LOCK whole_machine_pipelines)
set_tests_properties(py.test_slurm_jobs PROPERTIES RUN_SERIAL TRUE)
# The multi-node tests (network namespaces as hosts) time how fast the survivors of a lost host
# end, against distributed.timeout_s: alone, not beside whatever else would share the 2 cores.
set_tests_properties(py.test_multinode PROPERTIES RUN_SERIAL TRUE)
