// Placeholder so the data library has a translation unit until its first module lands.
