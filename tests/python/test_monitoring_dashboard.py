"""The Grafana dashboard and the alert rules against real runs, as a user would run them: a
real Prometheus (the shipped prometheus.yml) scrapes a real `chimera distill` through its
file-SD targets and a real Pushgateway that `chimera build-cache` and `chimera eval` push to.

While distill trains, every panel's expression must return data for "job = All" (GPU-only
panels exempt on CPU, saying why); once each process ended cleanly (exit 0, or 75 after
SIGUSR1), no target is left and no alert expression selects the run, while a killed
build-cache keeps its target and pages. Without the Prometheus binaries the tests skip unless
CHIMERA_REQUIRE_TOOLS=1 (tests/python/external_tools.py).
"""
import json
import os
import shutil
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import pytest
import yaml

from external_tools import need_tools
from test_monitoring_prometheus import (CHIMERA, MONITORING, TINY, dashboard_exprs, free_port, grafana_to_promql,
                                        prometheus_config, pushed_samples, pushgateway, start_prometheus, stop)

JOB = f"chimera-dash-{os.getpid()}"
CRASH_JOB = f"chimera-dash-crash-{os.getpid()}"
ALL = ".*"  # Grafana's "All" for the job variable
STEPS = 100000
# Panels a CPU run cannot feed, and why.
EXEMPT_ON_CPU = {
    "GPU memory": "the CUDA caching allocator's numbers; a CPU run has none (and exports none)",
}
# A CPU has no known peak FLOP/s: distill states one, so the MFU panel has data here too.
PEAK_FLOPS = 1e11


def chimera(cwd, *args, env=None):
    p = subprocess.run([CHIMERA, *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=300, env=env)
    assert p.returncode == 0, f"chimera {' '.join(map(str, args))}: {p.returncode}\n{p.stdout[-3000:]}{p.stderr[-3000:]}"
    return p


def monitoring(sd_file, job=JOB, gateway=None):
    args = ["monitoring.enabled=true", f"monitoring.port={free_port()}", "monitoring.next_free_port=true",
            f"monitoring.job={job}", f"monitoring.sd_file={sd_file}"]
    if gateway:
        args += [f"monitoring.pushgateway={gateway}", "monitoring.push_every_s=0.2"]
    return args


def wait_until(what, predicate, timeout=180, proc=None, log=None):
    """Until predicate() holds; fails early when `proc` ends. Generous: a loaded 2-core machine."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        if predicate():
            return
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"{what}: the process ended ({proc.returncode}):\n" + log.read_text()[-3000:])
        time.sleep(0.5)
    raise AssertionError(f"{what}: not after {timeout} s" + ("\n" + log.read_text()[-3000:] if log else ""))


def active_targets(prom, job):
    return [t for t in prom.api("targets", state="active")["activeTargets"] if t["labels"].get("job") == job]


def no_progress_expr(threshold_s):
    """ChimeraNoProgress's expression as shipped, with another threshold."""
    rules = yaml.safe_load((MONITORING / "prometheus" / "chimera-alerts.yml").read_text())
    expr = next(r["expr"] for g in rules["groups"] for r in g["rules"] if r.get("alert") == "ChimeraNoProgress")
    assert "> 600" in expr, expr
    return expr.replace("> 600", f"> {threshold_s}")


@pytest.fixture(scope="module")
def runs():
    need_tools("prometheus", "promtool", "prometheus-pushgateway")
    tmp = Path(tempfile.mkdtemp(prefix="chimera-dash-"))
    sd_dir = tmp / "sd"
    sd_dir.mkdir()
    prom_proc = distill = None
    try:
        with pushgateway() as gateway:
            chimera(tmp, "simulate", "--config", TINY, "data.split=train")
            chimera(tmp, "simulate", "--config", TINY, "data.split=test")
            chimera(tmp, "train-teacher", "--config", TINY, "train.steps=2", "train.out=teacher")
            prom_proc, prom = start_prometheus(tmp, prometheus_config(tmp, sd_dir, gateway))

            # Short stages push; each ends cleanly and takes its SD targets down.
            chimera(tmp, "build-cache", "--config", TINY, "distill.teacher_checkpoint=teacher", "cache.out=cache",
                    *monitoring(sd_dir / "cache.json", gateway=gateway))
            chimera(tmp, "eval", "--config", TINY, "eval.checkpoints=[teacher]", "eval.episodes=2", "eval.out=eval",
                    *monitoring(sd_dir / "eval.json", gateway=gateway))
            left_after_short_stages = sorted(p.name for p in sd_dir.iterdir())

            # Distill trains (scraped) until SIGUSR1 stops it with a checkpoint.
            distill_sd, distill_log = sd_dir / "distill.json", tmp / "distill.log"
            distill = subprocess.Popen(
                [CHIMERA, "distill", "--config", str(TINY), "distill.teacher=cache", "distill.cache=cache",
                 "distill.teacher_checkpoint=teacher", f"train.steps={STEPS}", "train.max_minutes=8",
                 "train.log_every=50", "checkpoint.every_steps=10", "checkpoint.keep=1", "distill.out=student",
                 f"monitoring.peak_flops={PEAK_FLOPS}", *monitoring(distill_sd)],
                cwd=tmp, stdout=open(distill_log, "w"), stderr=subprocess.STDOUT, start_new_session=True)
            scraped = f'count_over_time(chimera_steps_total{{job="{JOB}",stage="distill"}}[1m])'
            wait_until("distill scraped 6 times",
                       lambda: any(float(r["value"][1]) >= 6 for r in prom.query(scraped)), proc=distill,
                       log=distill_log)
            wait_until("a distill checkpoint", lambda: prom.query(
                f'chimera_checkpoint_last_success_timestamp_seconds{{job="{JOB}",stage="distill"}}'),
                proc=distill, log=distill_log)
            wait_until("the pushed cache and eval groups scraped", lambda: len(prom.query(
                f'count_over_time(chimera_run_finished_timestamp_seconds{{job="{JOB}"}}[1m]) >= 3')) == 2)
            at = time.time()
            panels = {}
            for title, expr in dashboard_exprs():
                promql = grafana_to_promql(expr, ALL)
                panels.setdefault(title, []).append((promql, prom.query(promql, at=at)))
            distill_targets = json.loads(distill_sd.read_text())

            distill.send_signal(signal.SIGUSR1)
            rc = distill.wait(timeout=120)
            assert rc == 75, f"distill ended with {rc}:\n" + distill_log.read_text()[-3000:]
            wait_until("Prometheus dropped the ended run's targets", lambda: not active_targets(prom, JOB), 60)
            ended = time.time()
            yield dict(prom=prom, at=at, ended=ended, panels=panels, tmp=tmp, sd_dir=sd_dir, gateway=gateway,
                       left_after_short_stages=left_after_short_stages, distill_targets=distill_targets)
    finally:
        stop(distill)
        stop(prom_proc)
        shutil.rmtree(tmp, ignore_errors=True)


def test_every_panel_has_data_from_real_runs(runs):
    assert len(runs["panels"]) >= 20, sorted(runs["panels"])
    empty = []
    for title, queries in runs["panels"].items():
        if title in EXEMPT_ON_CPU:
            continue
        empty += [f"{title}: {promql}" for promql, result in queries if not result]
    assert not empty, "dashboard queries without data:\n" + "\n".join(empty)


def test_cpu_exempt_panels_are_empty_not_zero(runs):
    # The exemption hides no fake data: a CPU run exports no GPU memory.
    for title in EXEMPT_ON_CPU:
        assert title in runs["panels"], title
        for promql, result in runs["panels"][title]:
            assert result == [], (title, promql, result)


def test_mfu_is_the_model_flops_rate_over_the_stated_peak(runs):
    """distill's MFU: its steps' model FLOPs (models/train_flops.h) per second over monitoring.peak_flops.
    A tiny model on a 2-core CPU does 1e8-1e10 FLOP/s: the ratio is small but never 0 and never above 1;
    the eval and build-cache runs, which state no peak and train nothing, export none."""
    mfu = values(runs, "MFU per rank")
    assert mfu and all(0 < v < 1 for v in mfu.values()), mfu
    assert {dict(k)["stage"] for k in mfu} == {"distill"}, mfu
    rate = max(mfu.values()) * PEAK_FLOPS
    assert 1e6 < rate < 1e11, rate


def values(runs, title):
    ((_, result),) = runs["panels"][title]
    return {tuple(sorted(r["metric"].items())): float(r["value"][1]) for r in result}


def test_ranks_up_counts_the_run_not_the_pushgateway(runs):
    up = values(runs, "Ranks up")
    assert up == {(("job", JOB),): 1.0}, up  # one distill rank; the Pushgateway's target is no rank


def test_progress_and_eta(runs):
    progress = values(runs, "Run progress")
    (fraction,) = progress.values()
    assert 0 < fraction < 0.01, progress  # a few steps of 100 000
    eta = values(runs, "ETA")
    (seconds,) = eta.values()
    assert seconds > 60, eta


def test_eval_panel_shows_the_reported_accuracy(runs):
    results = json.loads((runs["tmp"] / "eval" / "results.json").read_text())
    expected = {}
    for model in results["models"]:
        for entry in model["table"]:
            total = entry["accuracy"]["total"]
            assert total > 0, entry
            for name, within in zip(("1m_10deg", "1m_90deg", "2m_90deg"), entry["accuracy"]["within"]):
                expected[(model["name"], name, str(entry["seq_len"]))] = within / total
    shown = {(dict(k)["model"], dict(k)["threshold"], dict(k)["seq_len"]): v
             for k, v in values(runs, "Eval accuracy").items()}
    assert shown.keys() == expected.keys(), (shown, expected)
    for key, value in expected.items():
        assert shown[key] == pytest.approx(value), key


def test_stages_finished_panel(runs):
    finished = {(dict(k)["stage"], dict(k)["outcome"]) for k in values(runs, "Stages finished")}
    assert finished == {("cache", "complete"), ("eval", "complete")}, finished


def test_clean_ends_leave_nothing_that_alerts(runs):
    prom = runs["prom"]
    # Every process took its SD targets down: build-cache and eval at exit 0, distill at 75.
    assert runs["left_after_short_stages"] == [], runs["left_after_short_stages"]
    assert [g["labels"]["stage"] for g in runs["distill_targets"]] == ["distill"]
    assert sorted(p.name for p in runs["sd_dir"].iterdir()) == []
    assert not active_targets(prom, JOB)
    # The Pushgateway still serves the short stages' last pushes, marked finished...
    marks = pushed_samples(runs["gateway"], "chimera_run_finished_timestamp_seconds")
    assert sorted(('stage="cache"' in l, 'outcome="complete"' in l) for l, _ in marks) == [(False, True), (True, True)]
    # ...which is what keeps the hang alert quiet: even at a 0 s threshold it selects
    # nothing of the run, while without the mark it would select both pushed groups.
    now = time.time()
    assert prom.query(no_progress_expr(0).replace("chimera_last_progress_timestamp_seconds",
                                                  f'chimera_last_progress_timestamp_seconds{{job="{JOB}"}}'),
                      at=now) == []
    unmarked = prom.query(f'time() - chimera_last_progress_timestamp_seconds{{job="{JOB}"}} > 0', at=now)
    assert sorted(r["metric"]["stage"] for r in unmarked) == ["cache", "eval"], unmarked
    # An ended rank's scrapes can fail for the few seconds before Prometheus applies the SD
    # change (its discovery manager batches updates): ChimeraRankDown may be pending then,
    # never for its 2 minutes. Nothing fired, and nothing stays pending.
    firing = prom.query(f'max_over_time(ALERTS{{job="{JOB}",alertstate="firing"}}[10m])')
    assert firing == [], firing
    wait_until("no alert left for the finished run", lambda: not prom.query(f'ALERTS{{job="{JOB}"}}'), 30)


def test_a_killed_build_cache_keeps_its_target_and_pages(runs):
    prom, tmp, sd = runs["prom"], runs["tmp"], runs["sd_dir"] / "crash.json"
    log = tmp / "crash.log"
    env = dict(os.environ, CHIMERA_CACHE_TEST_CHUNK_DELAY_S="20")
    proc = subprocess.Popen([CHIMERA, "build-cache", "--config", str(TINY), "distill.teacher_checkpoint=teacher",
                             "cache.out=crash-cache", *monitoring(sd, job=CRASH_JOB, gateway=runs["gateway"])],
                            cwd=tmp, env=env, stdout=open(log, "w"), stderr=subprocess.STDOUT,
                            start_new_session=True)
    try:
        wait_until("the crash job scraped", lambda: prom.query(f'up{{job="{CRASH_JOB}"}} == 1'), proc=proc, log=log)
        wait_until("its first push", lambda: pushed_samples(runs["gateway"], "chimera_steps_total") and any(
            CRASH_JOB in l for l, _ in pushed_samples(runs["gateway"], "chimera_steps_total")), proc=proc, log=log)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        stop(proc)
    assert sd.exists(), "a crash must leave its targets listed"
    wait_until("ChimeraRankDown pending for the killed rank", lambda: prom.query(
        f'ALERTS{{alertname="ChimeraRankDown",job="{CRASH_JOB}",rank="0"}}'), 30)
    # Its pushed copy has no finished mark: the hang alert takes it once 10 minutes pass.
    crashed = prom.query(no_progress_expr(0).replace(
        "chimera_last_progress_timestamp_seconds", f'chimera_last_progress_timestamp_seconds{{job="{CRASH_JOB}"}}'))
    assert [r["metric"]["stage"] for r in crashed] == ["cache"], crashed
