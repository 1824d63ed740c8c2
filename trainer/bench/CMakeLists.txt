# Benchmarks (chimera bench): timed cases beside the PyTorch references, never linked into training.
chimera_add_library(chimera_bench DEPS chimera_trainer)
