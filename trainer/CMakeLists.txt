# trainer/: config, training loops, reducer, cache builder, eval; and the CLI.
chimera_add_library(chimera_trainer EXCLUDE "/cli/"
  DEPS chimera_models chimera_data chimera_checkpoints chimera_monitoring chimera_launch
       chimera_yaml)

file(GLOB cli_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cli/*.cpp)
add_executable(chimera ${cli_sources})
target_link_libraries(chimera PRIVATE chimera_trainer CLI11::CLI11)
chimera_use_pch(chimera)
set_target_properties(chimera PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
