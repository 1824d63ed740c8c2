# checkpoints/: checkpoint format, atomic save, resume, retention, HDF5 export.
chimera_add_library(chimera_checkpoints DEPS chimera_common chimera_yaml chimera_hdf5 Threads::Threads)
