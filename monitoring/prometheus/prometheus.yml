# Prometheus scrape config for Chimera runs.
# Rank 0 of every run writes a file-SD JSON (monitoring.sd_file) listing each
# rank's /metrics endpoint; point monitoring.sd_file of every run into the
# directory below (one file per run, e.g. <dir>/<job>.json) and Prometheus
# finds new multi-node jobs without edits or restarts. A run that ends cleanly
# removes its file, so its targets go away instead of failing.
#   prometheus --config.file=monitoring/prometheus/prometheus.yml
global:
  scrape_interval: 15s
  scrape_timeout: 10s
  evaluation_interval: 15s

rule_files:
  - chimera-alerts.yml

scrape_configs:
  - job_name: chimera
    # Keep the run's own job/stage/rank/host labels (the SD file sets the same
    # job, stage and rank as target labels, so `up` carries them too).
    honor_labels: true
    file_sd_configs:
      - files:
          - /var/lib/chimera/prometheus-sd/*.json
        refresh_interval: 1m

  # Short batch jobs (cache builds without scrape access) push here instead.
  - job_name: chimera-pushgateway
    honor_labels: true
    static_configs:
      - targets: ["127.0.0.1:9091"]
