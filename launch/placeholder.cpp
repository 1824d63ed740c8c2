// Placeholder so the launch library has a translation unit until its first module lands.
