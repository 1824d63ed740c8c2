"""Static checks of the shipped monitoring files with the real tools: promtool
accepts the scrape config and the alert rules, the alert unit tests pass (the
run's life: clean end, requeue, crash, hang), and the Grafana dashboard is
importable and complete. (The same files against a live Prometheus:
test_monitoring_prometheus.py, test_monitoring_dashboard.py.) The promtool tests skip without promtool
unless CHIMERA_REQUIRE_TOOLS=1 (tests/python/external_tools.py)."""
import json
import os
import re
import subprocess
from pathlib import Path

import pytest

from external_tools import need_tools

SOURCE = Path(os.environ.get("CHIMERA_SOURCE_DIR", Path(__file__).resolve().parents[2]))
PROM_DIR = SOURCE / "monitoring" / "prometheus"
DASHBOARD = SOURCE / "monitoring" / "grafana" / "chimera-training.json"

# What TrainingMetrics and ProcessMetrics export (monitoring/training_metrics.cpp, process_metrics.cpp),
# plus Prometheus' own `up`.
EXPORTED = {
    "chimera_steps_total", "chimera_samples_total", "chimera_frames_total", "chimera_bad_steps_total",
    "chimera_loss", "chimera_learning_rate", "chimera_grad_norm", "chimera_step_duration_seconds_bucket",
    "chimera_step_duration_seconds_sum", "chimera_step_duration_seconds_count",
    "chimera_data_wait_seconds_total", "chimera_allreduce_exposed_seconds_total",
    "chimera_throughput_frames_per_second", "chimera_mfu_ratio", "chimera_gpu_memory_bytes",
    "chimera_cache_targets_total", "chimera_cache_build_targets_total", "chimera_checkpoint_duration_seconds",
    "chimera_checkpoint_last_success_timestamp_seconds", "chimera_checkpoint_expected_interval_seconds",
    "chimera_checkpoint_failures_total", "chimera_last_progress_timestamp_seconds",
    "chimera_start_timestamp_seconds", "chimera_eval_accuracy", "chimera_pushgateway_failures_total",
    "chimera_run_step", "chimera_run_steps_planned", "chimera_run_finished_timestamp_seconds", "chimera_build_info",
    "process_cpu_seconds_total", "process_resident_memory_bytes", "process_virtual_memory_bytes",
    "process_start_time_seconds", "process_open_fds", "process_max_fds", "process_threads",
    "up",
}

# Dashboard schemaVersion of each Grafana release (Grafana's DashboardMigrator): the
# dashboard's schemaVersion must be that of the Grafana version its __requires names.
GRAFANA_SCHEMA_VERSION = {"9.0.0": 36, "9.1.0": 37, "10.0.0": 38, "10.3.0": 39}


def promtool(*args):
    need_tools("promtool")  # skips without it (GPU nodes), fails under CHIMERA_REQUIRE_TOOLS=1
    p = subprocess.run(["promtool", *args], capture_output=True, text=True, cwd=PROM_DIR)
    assert p.returncode == 0, f"promtool {' '.join(args)}:\n{p.stdout}{p.stderr}"
    return p.stdout + p.stderr


def test_promtool_check_config():
    out = promtool("check", "config", "prometheus.yml")
    assert "SUCCESS: 1 rule files found" in out, out


def test_promtool_check_rules():
    out = promtool("check", "rules", "chimera-alerts.yml")
    assert "SUCCESS" in out, out


def test_alert_rules_unit_tests():
    # Hang, NaN/bad steps, stale checkpoint, straggler and rank down, each firing
    # for the bad rank only (monitoring/prometheus/chimera-alerts.test.yml).
    promtool("test", "rules", "chimera-alerts.test.yml")


def test_alert_rules_follow_the_run_life():
    # Clean end (exit 0) and requeue (75) quiet, crash and hang paging, through the scraped
    # targets and the Pushgateway's copy (monitoring/prometheus/chimera-lifecycle.test.yml).
    promtool("test", "rules", "chimera-lifecycle.test.yml")


def seconds(duration):
    """A Prometheus duration like '90s', '2m', '1h' in seconds."""
    m = re.fullmatch(r"(\d+)(s|m|h)", duration)
    assert m, duration
    return int(m.group(1)) * {"s": 1, "m": 60, "h": 3600}[m.group(2)]


def test_removed_targets_are_dropped_before_rank_down_fires():
    # A clean end removes the SD file; until Prometheus rereads it (inotify, else every
    # refresh_interval) the ended ranks fail their scrapes, which must not last the alert's `for`.
    import yaml
    cfg = yaml.safe_load((PROM_DIR / "prometheus.yml").read_text())
    job = next(j for j in cfg["scrape_configs"] if j["job_name"] == "chimera")
    refresh = seconds(job["file_sd_configs"][0]["refresh_interval"])
    rules = yaml.safe_load((PROM_DIR / "chimera-alerts.yml").read_text())
    rank_down = next(r for g in rules["groups"] for r in g["rules"] if r.get("alert") == "ChimeraRankDown")
    assert refresh + seconds(cfg["global"]["scrape_interval"]) < seconds(rank_down["for"]), (refresh, rank_down)


def test_per_rank_alerts_skip_finished_runs():
    import yaml
    rules = yaml.safe_load((PROM_DIR / "chimera-alerts.yml").read_text())
    alerts = {r["alert"]: r["expr"] for g in rules["groups"] for r in g["rules"] if "alert" in r}
    for name in ("ChimeraNoProgress", "ChimeraBadSteps", "ChimeraCheckpointStale", "ChimeraStraggler"):
        assert "unless on (job, stage, rank) chimera_run_finished_timestamp_seconds" in alerts[name], name


def test_scrape_config_uses_file_sd_and_keeps_run_labels():
    import yaml
    cfg = yaml.safe_load((PROM_DIR / "prometheus.yml").read_text())
    job = next(j for j in cfg["scrape_configs"] if j["job_name"] == "chimera")
    assert job["honor_labels"] is True
    assert job["file_sd_configs"][0]["files"][0].endswith("*.json")


@pytest.fixture(scope="module")
def dashboard():
    return json.loads(DASHBOARD.read_text())


def test_dashboard_schema_version_is_the_required_grafanas(dashboard):
    grafana = next(r["version"] for r in dashboard["__requires"] if r["id"] == "grafana")
    assert grafana in GRAFANA_SCHEMA_VERSION, f"add Grafana {grafana}'s schemaVersion to the table"
    assert dashboard["schemaVersion"] == GRAFANA_SCHEMA_VERSION[grafana], (grafana, dashboard["schemaVersion"])


def test_dashboard_variables(dashboard):
    variables = {v["name"]: v for v in dashboard["templating"]["list"]}
    assert variables["datasource"]["type"] == "datasource"
    assert variables["datasource"]["query"] == "prometheus"
    for name in ("job", "rank"):
        assert variables[name]["type"] == "query"
        assert variables[name]["multi"] and variables[name]["includeAll"]
        assert "label_values(chimera_steps_total" in variables[name]["definition"]


def test_dashboard_panels_use_the_datasource_variable_and_have_unique_ids(dashboard):
    ids = [p["id"] for p in dashboard["panels"]]
    assert len(ids) == len(set(ids))
    for p in dashboard["panels"]:
        if p["type"] == "row":
            continue
        assert p["datasource"]["uid"] == "${datasource}", p["title"]
        assert p["targets"], p["title"]
        for t in p["targets"]:
            assert t["datasource"]["uid"] == "${datasource}", p["title"]
            assert 'job=~"$job"' in t["expr"] and 'rank=~"$rank"' in t["expr"], (p["title"], t["expr"])


def test_dashboard_has_the_required_panels(dashboard):
    titles = " | ".join(p["title"].lower() for p in dashboard["panels"])
    for needed in ("loss components", "learning rate", "step time percentiles", "throughput per rank",
                   "mfu per rank", "straggler", "exposed all-reduce", "data wait", "gpu memory",
                   "cache hit rate", "checkpoint age", "eval accuracy", "run progress", "eta", "build",
                   "stages finished", "straggler ratio", "cache build rate"):
        assert needed in titles, needed


def panel(dashboard, title_start):
    return next(p for p in dashboard["panels"] if p["title"].lower().startswith(title_start))


def test_dashboard_units_fit_what_each_panel_draws(dashboard):
    units = {"throughput per rank": "suffix: frames/s", "cache build rate": "suffix: targets/s",
             "cache hit rate": "percentunit", "straggler ratio": "none", "straggler: slowest": "s",
             "data wait": "percentunit", "mfu per rank": "percentunit", "eval accuracy": "percentunit",
             "run progress": "percentunit", "eta": "s", "gpu memory": "bytes"}
    for title, unit in units.items():
        assert panel(dashboard, title)["fieldConfig"]["defaults"]["unit"] == unit, title
    # One quantity per panel: the seconds panel draws no ratio, the percent axis no rate.
    assert all(" / quantile" not in t["expr"] for t in panel(dashboard, "straggler: slowest")["targets"])
    assert all("cache_build" not in t["expr"] for t in panel(dashboard, "cache hit rate")["targets"])


def test_ranks_up_leaves_the_pushgateway_out(dashboard):
    (target,) = panel(dashboard, "ranks up")["targets"]
    assert 'job!="chimera-pushgateway"' in target["expr"], target["expr"]


def test_dashboard_queries_only_name_exported_metrics(dashboard):
    exprs = [t["expr"] for p in dashboard["panels"] for t in p.get("targets", [])]
    functions = {"rate", "increase", "sum", "avg", "max", "min", "count", "by", "time", "histogram_quantile",
                 "quantile", "or", "and", "on", "group_left"}
    for expr in exprs:
        no_strings = re.sub(r'"[^"]*"', '""', expr)
        no_labels = re.sub(r"\{[^}]*\}", "", no_strings)
        no_ranges = re.sub(r"\[[^\]]*\]", "", no_labels)
        names = set(re.findall(r"[a-zA-Z_:][a-zA-Z0-9_:]*", no_ranges)) - functions - {"le", "job", "stage",
                                                                                        "component", "threshold",
                                                                                        "seq_len", "rank", "model",
                                                                                        "outcome", "version", "cuda"}
        assert names <= EXPORTED, (expr, names - EXPORTED)
