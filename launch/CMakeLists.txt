# launch/: process-group bootstrap, communicators (MPI, NCCL), signals.
chimera_add_library(chimera_launch DEPS chimera_mpi chimera_nccl Threads::Threads)
