# checkpoints/: checkpoint format, atomic save, resume, retention.
chimera_add_library(chimera_checkpoints DEPS chimera_yaml chimera_hdf5)
