# checkpoints/: checkpoint format, atomic save, resume, retention, HDF5 export.
# OpenSSL (libcrypto) gives the sha256 of every checkpoint file.
find_package(OpenSSL REQUIRED)
chimera_add_library(chimera_checkpoints DEPS chimera_yaml chimera_hdf5 OpenSSL::Crypto Threads::Threads)
