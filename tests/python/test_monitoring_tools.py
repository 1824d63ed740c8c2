"""Static checks of the shipped monitoring files with the real tools: promtool
accepts the scrape config and the alert rules, the alert unit tests pass, and
the Grafana dashboard is importable and complete. (The same files against a
live Prometheus: test_monitoring_prometheus.py.) The promtool tests skip without promtool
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

# What TrainingMetrics exports (monitoring/training_metrics.cpp), plus Prometheus' own `up`.
EXPORTED = {
    "chimera_steps_total", "chimera_samples_total", "chimera_frames_total", "chimera_bad_steps_total",
    "chimera_loss", "chimera_learning_rate", "chimera_grad_norm", "chimera_step_duration_seconds_bucket",
    "chimera_step_duration_seconds_sum", "chimera_step_duration_seconds_count",
    "chimera_data_wait_seconds_total", "chimera_allreduce_exposed_seconds_total",
    "chimera_throughput_frames_per_second", "chimera_mfu_ratio", "chimera_gpu_memory_bytes",
    "chimera_cache_targets_total", "chimera_cache_build_targets_total", "chimera_checkpoint_duration_seconds",
    "chimera_checkpoint_last_success_timestamp_seconds", "chimera_checkpoint_expected_interval_seconds",
    "chimera_checkpoint_failures_total", "chimera_last_progress_timestamp_seconds",
    "chimera_start_timestamp_seconds", "chimera_eval_accuracy", "chimera_pushgateway_failures_total", "up",
}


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


def test_scrape_config_uses_file_sd_and_keeps_run_labels():
    import yaml
    cfg = yaml.safe_load((PROM_DIR / "prometheus.yml").read_text())
    job = next(j for j in cfg["scrape_configs"] if j["job_name"] == "chimera")
    assert job["honor_labels"] is True
    assert job["file_sd_configs"][0]["files"][0].endswith("*.json")


@pytest.fixture(scope="module")
def dashboard():
    return json.loads(DASHBOARD.read_text())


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
                   "cache hit rate", "checkpoint age", "eval accuracy"):
        assert needed in titles, needed


def test_dashboard_queries_only_name_exported_metrics(dashboard):
    exprs = [t["expr"] for p in dashboard["panels"] for t in p.get("targets", [])]
    functions = {"rate", "increase", "sum", "avg", "max", "min", "by", "time", "histogram_quantile",
                 "quantile", "or", "and", "on", "group_left"}
    for expr in exprs:
        no_strings = re.sub(r'"[^"]*"', '""', expr)
        no_labels = re.sub(r"\{[^}]*\}", "", no_strings)
        no_ranges = re.sub(r"\[[^\]]*\]", "", no_labels)
        names = set(re.findall(r"[a-zA-Z_:][a-zA-Z0-9_:]*", no_ranges)) - functions - {"le", "job", "stage",
                                                                                        "component", "threshold",
                                                                                        "seq_len"}
        assert names <= EXPORTED, (expr, names - EXPORTED)
