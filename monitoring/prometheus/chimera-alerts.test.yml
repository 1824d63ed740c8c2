# Unit tests of chimera-alerts.yml: `promtool test rules chimera-alerts.test.yml`
# (run by tests/python/test_monitoring_tools.py).
rule_files:
  - chimera-alerts.yml
evaluation_interval: 1m

tests:
  - name: hang after 10 minutes without progress
    interval: 1m
    input_series:
      - series: 'chimera_last_progress_timestamp_seconds{job="run",stage="teacher",rank="0",host="n0"}'
        values: '0+60x30'          # a step every minute
      - series: 'chimera_last_progress_timestamp_seconds{job="run",stage="teacher",rank="1",host="n1"}'
        values: '60x30'            # stuck since t=60 s
    alert_rule_test:
      - eval_time: 10m
        alertname: ChimeraNoProgress
        exp_alerts: []
      - eval_time: 15m
        alertname: ChimeraNoProgress
        exp_alerts:
          - exp_labels: {severity: critical, job: run, stage: teacher, rank: "1", host: n1}
            exp_annotations:
              summary: "run rank 1 (teacher, n1) made no progress for 10 minutes"
              description: "Last step 14m 0s ago: a hung collective, a stuck data loader or a deadlock."

  - name: bad steps and NaN losses
    interval: 1m
    input_series:
      - series: 'chimera_bad_steps_total{job="run",stage="distill",rank="0",host="n0"}'
        values: '0x10 1x10'
      - series: 'chimera_bad_steps_total{job="run",stage="distill",rank="1",host="n1"}'
        values: '0x20'
      - series: 'chimera_loss{job="run",stage="distill",rank="1",host="n1",component="dist"}'
        values: '1x10 NaN'
      - series: 'chimera_loss{job="run",stage="distill",rank="1",host="n1",component="rpe"}'
        values: '2x20'
    alert_rule_test:
      - eval_time: 5m
        alertname: ChimeraBadSteps
        exp_alerts: []
      - eval_time: 11m
        alertname: ChimeraBadSteps
        exp_alerts:
          - exp_labels: {severity: warning, job: run, stage: distill, rank: "0", host: n0}
            exp_annotations: {summary: "run rank 0 (distill) has NaN/Inf losses or skipped steps"}
          - exp_labels: {severity: warning, job: run, stage: distill, rank: "1", host: n1, component: dist}
            exp_annotations: {summary: "run rank 1 (distill) has NaN/Inf losses or skipped steps"}

  - name: checkpoint older than two expected intervals
    interval: 1m
    input_series:
      # rank 0 checkpoints every minute, rank 1 stopped after t=60 s, rank 2 never did.
      - series: 'chimera_checkpoint_last_success_timestamp_seconds{job="run",stage="teacher",rank="0",host="n0"}'
        values: '0+60x30'
      - series: 'chimera_checkpoint_last_success_timestamp_seconds{job="run",stage="teacher",rank="1",host="n1"}'
        values: '60x30'
      - series: 'chimera_start_timestamp_seconds{job="run",stage="teacher",rank="0",host="n0"}'
        values: '0x30'
      - series: 'chimera_start_timestamp_seconds{job="run",stage="teacher",rank="1",host="n1"}'
        values: '0x30'
      - series: 'chimera_start_timestamp_seconds{job="run",stage="teacher",rank="2",host="n2"}'
        values: '0x30'
      - series: 'chimera_checkpoint_expected_interval_seconds{job="run",stage="teacher",rank="0",host="n0"}'
        values: '120x30'
      - series: 'chimera_checkpoint_expected_interval_seconds{job="run",stage="teacher",rank="1",host="n1"}'
        values: '120x30'
      - series: 'chimera_checkpoint_expected_interval_seconds{job="run",stage="teacher",rank="2",host="n2"}'
        values: '120x30'
    alert_rule_test:
      - eval_time: 3m
        alertname: ChimeraCheckpointStale
        exp_alerts: []
      - eval_time: 15m
        alertname: ChimeraCheckpointStale
        exp_alerts:
          - exp_labels: {severity: warning, job: run, stage: teacher, rank: "1", host: n1}
            exp_annotations: {summary: "run rank 1: last checkpoint 14m 0s ago, more than 2 intervals"}
          - exp_labels: {severity: warning, job: run, stage: teacher, rank: "2", host: n2}
            exp_annotations: {summary: "run rank 2: last checkpoint 15m 0s ago, more than 2 intervals"}

  - name: a rank more than 1.5x slower than the median
    interval: 1m
    input_series:
      # One step per second of 2 s wall time everywhere; ranks 0 and 1 wait 1 s
      # in the all-reduce for rank 2, which waits for nobody.
      - series: 'chimera_step_duration_seconds_count{job="run",stage="teacher",rank="0",host="n0"}'
        values: '0+60x30'
      - series: 'chimera_step_duration_seconds_count{job="run",stage="teacher",rank="1",host="n1"}'
        values: '0+60x30'
      - series: 'chimera_step_duration_seconds_count{job="run",stage="teacher",rank="2",host="n2"}'
        values: '0+60x30'
      - series: 'chimera_step_duration_seconds_sum{job="run",stage="teacher",rank="0",host="n0"}'
        values: '0+120x30'
      - series: 'chimera_step_duration_seconds_sum{job="run",stage="teacher",rank="1",host="n1"}'
        values: '0+120x30'
      - series: 'chimera_step_duration_seconds_sum{job="run",stage="teacher",rank="2",host="n2"}'
        values: '0+120x30'
      - series: 'chimera_allreduce_exposed_seconds_total{job="run",stage="teacher",rank="0",host="n0"}'
        values: '0+60x30'
      - series: 'chimera_allreduce_exposed_seconds_total{job="run",stage="teacher",rank="1",host="n1"}'
        values: '0+60x30'
      - series: 'chimera_allreduce_exposed_seconds_total{job="run",stage="teacher",rank="2",host="n2"}'
        values: '0x30'
    promql_expr_test:
      - expr: chimera:step_busy_seconds:mean5m
        eval_time: 10m
        exp_samples:
          - labels: 'chimera:step_busy_seconds:mean5m{job="run",stage="teacher",rank="0",host="n0"}'
            value: 1
          - labels: 'chimera:step_busy_seconds:mean5m{job="run",stage="teacher",rank="1",host="n1"}'
            value: 1
          - labels: 'chimera:step_busy_seconds:mean5m{job="run",stage="teacher",rank="2",host="n2"}'
            value: 2
    alert_rule_test:
      - eval_time: 20m
        alertname: ChimeraStraggler
        exp_alerts:
          - exp_labels: {severity: warning, job: run, stage: teacher, rank: "2", host: n2}
            exp_annotations: {summary: "run rank 2 (n2) is more than 1.5x slower than the median rank"}

  - name: a rank that stopped answering
    interval: 1m
    input_series:
      - series: 'up{job="run",stage="teacher",rank="0",instance="n0:9400"}'
        values: '1x10'
      - series: 'up{job="run",stage="teacher",rank="1",instance="n0:9401"}'
        values: '1 1 0x10'
    alert_rule_test:
      - eval_time: 6m
        alertname: ChimeraRankDown
        exp_alerts:
          - exp_labels: {severity: critical, job: run, stage: teacher, rank: "1", instance: "n0:9401"}
            exp_annotations: {summary: "run rank 1 at n0:9401 does not answer scrapes"}
