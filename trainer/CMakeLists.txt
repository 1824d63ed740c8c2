# trainer/: one library per role, each linking only the ones below it, and the CLI as the one
# application:
#   chimera_config   config/     the typed config (YAML, overrides, validation)
#   chimera_runtime  (below)     what every stage shares: device, exit codes, run folder and data
#                                set, models from the config, the teacher's targets
#   chimera_cache    cache/      the teacher-target cache (build-cache, its reader and prefetcher)
#   chimera_eval     eval/       evaluation, reports, validation during training
#   chimera_trainer  (the rest)  the training loops: session, reducer, optimizer, stages, quickstart
#   chimera_bench    bench/      benchmarks (chimera bench)
#   chimera          cli/        the command line
add_subdirectory(config)
set(runtime_sources runtime.cpp run_setup.cpp model_factory.cpp teacher_targets.cpp)
chimera_add_library(chimera_runtime SOURCES ${runtime_sources}
  DEPS chimera_config chimera_models chimera_data chimera_checkpoints chimera_monitoring chimera_launch)
add_subdirectory(cache)
add_subdirectory(eval)
set(not_the_loops "/cli/" "/config/" "/cache/" "/eval/" "/bench/")
foreach(file ${runtime_sources})
  string(REPLACE "." "\\." pattern "/${file}$")
  list(APPEND not_the_loops "${pattern}")
endforeach()
chimera_add_library(chimera_trainer EXCLUDE ${not_the_loops} DEPS chimera_cache chimera_eval chimera_runtime)
add_subdirectory(bench)

file(GLOB cli_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cli/*.cpp)
add_executable(chimera ${cli_sources})
target_link_libraries(chimera PRIVATE chimera_bench chimera_trainer CLI11::CLI11)
chimera_use_pch(chimera)
set_target_properties(chimera PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
