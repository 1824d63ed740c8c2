// Placeholder so the checkpoints library has a translation unit until its first module lands.
