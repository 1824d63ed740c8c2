# launch/: process-group bootstrap, communicators (MPI, NCCL), signals.
chimera_add_library(chimera_launch DEPS chimera_mpi chimera_nccl Threads::Threads)
# The MPI C API only: OpenMPI's mpi.h would otherwise pull in its deprecated C++
# bindings, which need libmpi_cxx at link time.
target_compile_definitions(chimera_launch PUBLIC OMPI_SKIP_MPICXX=1 MPICH_SKIP_MPICXX=1)
