# data/: simulator, HDF5 episode schema, readers, sampler, batching.
chimera_add_library(chimera_data DEPS chimera_common chimera_pose chimera_hdf5 Threads::Threads)
