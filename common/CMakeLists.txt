# common/: the floor every folder may use (no project dependency): the SHA-256 of manifests,
# checkpoints and caches (OpenSSL's libcrypto).
find_package(OpenSSL REQUIRED)
chimera_add_library(chimera_common DEPS OpenSSL::Crypto)
