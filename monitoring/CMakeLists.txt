# monitoring/: metrics registry and Prometheus exporter.
chimera_add_library(chimera_monitoring DEPS chimera_prometheus)
