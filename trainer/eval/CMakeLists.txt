# Evaluation (chimera eval), its reports, and validation during training.
chimera_add_library(chimera_eval DEPS chimera_runtime)
