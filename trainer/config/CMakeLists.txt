# The typed config (`chimera config`, every stage reads it).
chimera_add_library(chimera_config DEPS chimera_models chimera_yaml)
