// Placeholder so the models library has a translation unit until its first module lands.
