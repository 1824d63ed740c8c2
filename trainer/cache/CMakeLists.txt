# The teacher-target cache: chimera build-cache writes it, distillation reads it.
chimera_add_library(chimera_cache DEPS chimera_runtime)
