# How the alert rules follow a run's life: `promtool test rules chimera-lifecycle.test.yml`
# (run by tests/python/test_monitoring_tools.py).
#
# A run is seen twice: its ranks' own series, scraped through rank 0's file-SD
# targets, and (with monitoring.pushgateway) the Pushgateway's copy of its last
# push, which the Pushgateway keeps serving after the process is gone.
# Clean end (exit 0 or 75): the SD file is removed, so the scraped series go
# stale, and the last push carries chimera_run_finished_timestamp_seconds.
# Crash: the targets stay listed and fail (up == 0), the pushed copy has no mark.
rule_files:
  - chimera-alerts.yml
evaluation_interval: 1m

tests:
  - name: a clean end (exit 0) leaves nothing that alerts
    interval: 1m
    input_series:
      # Scraped ranks: targets removed at t=6m.
      - series: 'up{job="run",stage="teacher",rank="0",instance="n0:9400"}'
        values: '1x5 stale'
      - series: 'chimera_last_progress_timestamp_seconds{job="run",stage="teacher",rank="0",host="n0"}'
        values: '0+60x5 stale'
      # The Pushgateway's copy of build-cache: frozen after its last push at
      # t=5m, which carried the mark. It never checkpointed.
      - series: 'chimera_last_progress_timestamp_seconds{job="run",stage="cache",rank="0",host="n0"}'
        values: '0+60x5 300x60'
      - series: 'chimera_start_timestamp_seconds{job="run",stage="cache",rank="0",host="n0"}'
        values: '0x65'
      - series: 'chimera_checkpoint_expected_interval_seconds{job="run",stage="cache",rank="0",host="n0"}'
        values: '60x65'
      - series: 'chimera_bad_steps_total{job="run",stage="cache",rank="0",host="n0"}'
        values: '0x4 1x60'
      - series: 'chimera_run_finished_timestamp_seconds{job="run",stage="cache",rank="0",host="n0",outcome="complete"}'
        values: '_x5 300x60'
    alert_rule_test:
      - {eval_time: 8m, alertname: ChimeraBadSteps, exp_alerts: []}
      - {eval_time: 20m, alertname: ChimeraNoProgress, exp_alerts: []}
      - {eval_time: 20m, alertname: ChimeraRankDown, exp_alerts: []}
      - {eval_time: 20m, alertname: ChimeraCheckpointStale, exp_alerts: []}
      - {eval_time: 60m, alertname: ChimeraNoProgress, exp_alerts: []}
      - {eval_time: 60m, alertname: ChimeraCheckpointStale, exp_alerts: []}

  - name: a requeue (exit 75) is quiet until the resumed run hangs
    interval: 1m
    input_series:
      # Stopped with a checkpoint at t=5m; resumed at t=30m, when its first push
      # replaced the group (the mark goes); stuck from t=40m.
      - series: 'chimera_last_progress_timestamp_seconds{job="run",stage="distill",rank="0",host="n0"}'
        values: '0+60x5 300x24 1800+60x10 2400x30'
      - series: 'chimera_run_finished_timestamp_seconds{job="run",stage="distill",rank="0",host="n0",outcome="requeue"}'
        values: '_x5 300x24 stale'
      # Scraped ranks: gone at t=6m, back at t=30m.
      - series: 'up{job="run",stage="distill",rank="0",instance="n0:9400"}'
        values: '1x5 stale _x23 1x40'
    alert_rule_test:
      - {eval_time: 25m, alertname: ChimeraNoProgress, exp_alerts: []}
      - {eval_time: 25m, alertname: ChimeraRankDown, exp_alerts: []}
      - {eval_time: 45m, alertname: ChimeraNoProgress, exp_alerts: []}
      - eval_time: 55m
        alertname: ChimeraNoProgress
        exp_alerts:
          - exp_labels: {severity: critical, job: run, stage: distill, rank: "0", host: n0}
            exp_annotations:
              summary: "run rank 0 (distill, n0) made no progress for 10 minutes"
              description: "Last step 15m 0s ago: a hung collective, a stuck data loader or a deadlock."

  - name: a crash pages, through the scrape and through the Pushgateway
    interval: 1m
    input_series:
      # Killed at t=5m: the SD file still lists the rank, its scrapes fail.
      - series: 'up{job="run",stage="teacher",rank="1",instance="n1:9401"}'
        values: '1x4 0x30'
      # The pushed copy of a crashed build-cache: frozen, no mark.
      - series: 'chimera_last_progress_timestamp_seconds{job="run",stage="cache",rank="0",host="n0"}'
        values: '0+60x5 300x30'
      - series: 'chimera_start_timestamp_seconds{job="run",stage="cache",rank="0",host="n0"}'
        values: '0x35'
      - series: 'chimera_checkpoint_expected_interval_seconds{job="run",stage="cache",rank="0",host="n0"}'
        values: '60x35'
    alert_rule_test:
      - eval_time: 8m
        alertname: ChimeraRankDown
        exp_alerts:
          - exp_labels: {severity: critical, job: run, stage: teacher, rank: "1", instance: "n1:9401"}
            exp_annotations: {summary: "run rank 1 at n1:9401 does not answer scrapes"}
      - {eval_time: 14m, alertname: ChimeraNoProgress, exp_alerts: []}
      - eval_time: 17m
        alertname: ChimeraNoProgress
        exp_alerts:
          - exp_labels: {severity: critical, job: run, stage: cache, rank: "0", host: n0}
            exp_annotations:
              summary: "run rank 0 (cache, n0) made no progress for 10 minutes"
              description: "Last step 12m 0s ago: a hung collective, a stuck data loader or a deadlock."
      - eval_time: 17m
        alertname: ChimeraCheckpointStale
        exp_alerts:
          - exp_labels: {severity: warning, job: run, stage: cache, rank: "0", host: n0}
            exp_annotations: {summary: "run rank 0: last checkpoint 17m 0s ago, more than 2 intervals"}

  - name: a hang pages although another stage of the same job finished
    interval: 1m
    input_series:
      # The cache stage of job "run" ended cleanly; its teacher stage, still
      # scraped (up == 1), stopped stepping at t=2m.
      - series: 'chimera_run_finished_timestamp_seconds{job="run",stage="cache",rank="0",host="n0",outcome="complete"}'
        values: '60x30'
      - series: 'up{job="run",stage="teacher",rank="0",instance="n0:9400"}'
        values: '1x30'
      - series: 'chimera_last_progress_timestamp_seconds{job="run",stage="teacher",rank="0",host="n0"}'
        values: '0+60x2 120x28'
    alert_rule_test:
      - {eval_time: 11m, alertname: ChimeraNoProgress, exp_alerts: []}
      - eval_time: 13m
        alertname: ChimeraNoProgress
        exp_alerts:
          - exp_labels: {severity: critical, job: run, stage: teacher, rank: "0", host: n0}
            exp_annotations:
              summary: "run rank 0 (teacher, n0) made no progress for 10 minutes"
              description: "Last step 11m 0s ago: a hung collective, a stuck data loader or a deadlock."
      - {eval_time: 13m, alertname: ChimeraRankDown, exp_alerts: []}
