// Placeholder so the monitoring library has a translation unit until its first module lands.
