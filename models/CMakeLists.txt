# models/: encoders, teacher, student, decoders, losses, pose math. LibTorch only.
chimera_add_library(chimera_models)
