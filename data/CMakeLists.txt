# data/: simulator, HDF5 episode schema, readers, sampler, batching.
# OpenSSL (libcrypto) hashes the episode data for the manifests.
find_package(OpenSSL REQUIRED)
chimera_add_library(chimera_data DEPS chimera_models chimera_hdf5 OpenSSL::Crypto Threads::Threads)
