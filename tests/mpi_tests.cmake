# Multi-rank tests under a real `mpirun --oversubscribe` (included by
# tests/CMakeLists.txt). The same GoogleTest binaries also run at world size 1
# through plain ctest; here they run on 2 and 3 ranks (3: uneven shards).

# Test-only program for the stalled-rank test (communicator_test.cpp).
if(TARGET chimera_launch_tests)
  add_executable(chimera_stall_probe ${CMAKE_CURRENT_SOURCE_DIR}/launch/stall_probe.cpp)
  target_link_libraries(chimera_stall_probe PRIVATE chimera_launch)
  chimera_use_pch(chimera_stall_probe)
  add_dependencies(chimera_launch_tests chimera_stall_probe)
  target_compile_definitions(chimera_launch_tests PRIVATE
    CHIMERA_STALL_PROBE="$<TARGET_FILE:chimera_stall_probe>")

  foreach(np 2 3)
    chimera_add_mpi_test(launch.mpi.np${np} NP ${np} TARGET chimera_launch_tests
      FILTER "Communicator.*:Signals.*:RankZero.*")
  endforeach()
endif()

if(TARGET chimera_trainer_tests)
  foreach(np 2 3)
    chimera_add_mpi_test(trainer.mpi.grad_reducer.np${np} NP ${np} TARGET chimera_trainer_tests
      FILTER "GradReducer*")
  endforeach()
endif()
