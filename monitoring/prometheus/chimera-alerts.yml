# Alert rules for Chimera training runs (loaded by prometheus.yml).
# Every series carries job, stage, rank, host; alerts fire per rank.
# A process that ends cleanly (exit 0, or 75 to be requeued) removes its file-SD
# targets and exports chimera_run_finished_timestamp_seconds; the per-rank
# alerts skip a rank that has it, so the Pushgateway's last copy of a finished
# run stays quiet. A crash exports no mark: its targets stay listed (RankDown)
# and its pushed group stops moving (NoProgress).
groups:
  - name: chimera-recording
    rules:
      # Per-rank step time minus the exposed all-reduce wait: in synchronous
      # data-parallel training every rank's wall step time is the same (fast
      # ranks wait in the all-reduce for the slow one), so the straggler is the
      # rank that waits least, i.e. whose busy time is longest.
      - record: chimera:step_busy_seconds:mean5m
        expr: |
          (rate(chimera_step_duration_seconds_sum[5m]) - rate(chimera_allreduce_exposed_seconds_total[5m]))
            / rate(chimera_step_duration_seconds_count[5m])

  - name: chimera-training
    rules:
      - alert: ChimeraNoProgress
        # No step, checkpoint or heartbeat for 10 minutes while the exporter still answers: a hang.
        expr: |
          time() - chimera_last_progress_timestamp_seconds > 600
            unless on (job, stage, rank) chimera_run_finished_timestamp_seconds
        labels:
          severity: critical
        annotations:
          summary: "{{ $labels.job }} rank {{ $labels.rank }} ({{ $labels.stage }}, {{ $labels.host }}) made no progress for 10 minutes"
          description: "Last step {{ $value | humanizeDuration }} ago: a hung collective, a stuck data loader or a deadlock."

      - alert: ChimeraRankDown
        # The process behind a discovered target is gone (crash, OOM kill, lost node);
        # a clean end takes its targets out of the SD file instead. The file-SD
        # refresh_interval (prometheus.yml) must stay below this `for`.
        expr: up{job!="chimera-pushgateway"} == 0
        for: 2m
        labels:
          severity: critical
        annotations:
          summary: "{{ $labels.job }} rank {{ $labels.rank }} at {{ $labels.instance }} does not answer scrapes"

      - alert: ChimeraBadSteps
        # Skipped or non-finite steps, or a loss that is NaN/Inf right now.
        expr: |
          (increase(chimera_bad_steps_total[10m]) > 0 or chimera_loss != chimera_loss or abs(chimera_loss) == +Inf)
            unless on (job, stage, rank) chimera_run_finished_timestamp_seconds
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.job }} rank {{ $labels.rank }} ({{ $labels.stage }}) has NaN/Inf losses or skipped steps"

      - alert: ChimeraCheckpointStale
        # Older than two expected intervals (checkpoint.every_steps x mean step time);
        # a run that never checkpointed counts from its start.
        expr: |
          time() - (chimera_checkpoint_last_success_timestamp_seconds or chimera_start_timestamp_seconds)
            > 2 * chimera_checkpoint_expected_interval_seconds
            unless on (job, stage, rank) chimera_run_finished_timestamp_seconds
        for: 5m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.job }} rank {{ $labels.rank }}: last checkpoint {{ $value | humanizeDuration }} ago, more than 2 intervals"

      - alert: ChimeraStraggler
        expr: |
          chimera:step_busy_seconds:mean5m
            > on (job, stage) group_left ()
              (1.5 * quantile by (job, stage) (0.5, chimera:step_busy_seconds:mean5m))
            unless on (job, stage, rank) chimera_run_finished_timestamp_seconds
        for: 5m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.job }} rank {{ $labels.rank }} ({{ $labels.host }}) is more than 1.5x slower than the median rank"
