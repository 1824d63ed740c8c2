"""Monitoring end to end with the real tools: a real Prometheus server discovers
a 2-rank job through rank 0's file-SD JSON, scrapes it, evaluates our alert
rules, and answers every PromQL query of the Grafana dashboard; `promtool check
metrics` accepts what the ranks serve; a real Pushgateway receives pushes.

The scraped job is `scraped_job()`: today the stand-in rank in
tests/monitoring/fake_rank_test.cpp under mpirun; switching to a real 2-rank
`chimera train-teacher` run means changing only that function.

Everything binds to 127.0.0.1 on free ports, lives in a temp dir, and is
stopped in `finally` blocks.
"""
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

import pytest
import yaml

SOURCE = Path(os.environ.get("CHIMERA_SOURCE_DIR", Path(__file__).resolve().parents[2]))
MONITORING = SOURCE / "monitoring"
MPI_ENV = {"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
           "OMPI_MCA_rmaps_base_oversubscribe": "1", "OMPI_MCA_btl": "self,vader,tcp",
           "OMPI_MCA_btl_vader_single_copy_mechanism": "none"}
JOB = f"chimera-e2e-{os.getpid()}"
SCRAPE_S = 1


def monitoring_tests_binary():
    explicit = os.environ.get("CHIMERA_MONITORING_TESTS")
    if explicit:
        return Path(explicit)
    chimera = os.environ.get("CHIMERA_BIN")
    candidates = [Path(chimera).parent / "tests" / "chimera_monitoring_tests"] if chimera else []
    candidates += [SOURCE / d / "tests" / "chimera_monitoring_tests" for d in ("build", "build-mon")]
    for c in candidates:
        if c.exists():
            return c
    pytest.fail(f"chimera_monitoring_tests not built (looked at {[str(c) for c in candidates]}); "
                "build target chimera_monitoring_tests or set CHIMERA_MONITORING_TESTS")


def fake_rank_argv():
    return [str(monitoring_tests_binary()), "--gtest_also_run_disabled_tests",
            "--gtest_filter=FakeTrainingRank.DISABLED_Run", "--gtest_color=no"]


def scraped_job(base_port, sd_file, stop_file):
    """argv and env of the 2-rank job to scrape, serving on base_port + local rank
    and writing sd_file from rank 0. It runs until stop_file exists.

    For a real run: [mpirun, -np, 2, $CHIMERA_BIN, train-teacher, --config, configs/tiny.yaml,
    --set monitoring.enabled=true --set monitoring.port=<base_port> --set monitoring.sd_file=<sd_file>
    --set monitoring.job=<JOB>] (the trainer then ignores stop_file and ends by itself; see
    wait_for_samples, which also accepts a job that already ended)."""
    mpirun = shutil.which("mpirun") or "mpirun"
    argv = [mpirun, "--oversubscribe", "-np", "2"] + fake_rank_argv()
    env = dict(os.environ, **MPI_ENV, CHIMERA_MONITORING_PORT=str(base_port),
               CHIMERA_MONITORING_SD_FILE=str(sd_file), CHIMERA_MONITORING_JOB=JOB,
               CHIMERA_FAKE_RANK_STOP_FILE=str(stop_file), CHIMERA_FAKE_RANK_SECONDS="40")
    return argv, env


# --- helpers -----------------------------------------------------------------

def free_port(consecutive=1):
    """A port p with p .. p+consecutive-1 free on 127.0.0.1."""
    for _ in range(50):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            p = s.getsockname()[1]
        if p + consecutive > 65535:
            continue
        try:
            held = []
            for q in range(p, p + consecutive):
                h = socket.socket()
                held.append(h)
                h.bind(("127.0.0.1", q))
            return p
        except OSError:
            continue
        finally:
            for h in held:
                h.close()
    raise RuntimeError("no free ports")


def http_get(url, timeout=5):
    with urllib.request.urlopen(url, timeout=timeout) as r:
        return r.read().decode()


def stop(proc, timeout=10):
    """Ends a process group we started: SIGTERM, then SIGKILL."""
    if proc is None or proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=timeout)
    except (subprocess.TimeoutExpired, ProcessLookupError):
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(timeout=5)


def wait_http(url, proc, what, timeout=30):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"{what} exited with {proc.returncode}")
        try:
            http_get(url, timeout=1)
            return
        except OSError:
            time.sleep(0.1)
    raise RuntimeError(f"{what} not ready at {url} after {timeout} s")


class Prometheus:
    def __init__(self, port):
        self.url = f"http://127.0.0.1:{port}"

    def api(self, path, **params):
        try:
            body = json.loads(http_get(f"{self.url}/api/v1/{path}?{urllib.parse.urlencode(params)}"))
        except urllib.error.HTTPError as e:  # a bad query: show Prometheus' reason
            raise AssertionError(f"{path} {params}: HTTP {e.code}: {e.read().decode()}") from None
        assert body["status"] == "success", body
        return body["data"]

    def query(self, expr, at=None):
        params = {"query": expr}
        if at is not None:
            params["time"] = f"{at:.3f}"
        return self.api("query", **params)["result"]


def prometheus_config(tmp, sd_dir):
    """The shipped scrape config, with test intervals and paths."""
    cfg = yaml.safe_load((MONITORING / "prometheus" / "prometheus.yml").read_text())
    cfg["global"].update(scrape_interval=f"{SCRAPE_S}s", scrape_timeout=f"{SCRAPE_S}s",
                         evaluation_interval=f"{SCRAPE_S}s")
    cfg["rule_files"] = [str(MONITORING / "prometheus" / f) for f in cfg["rule_files"]]
    jobs = [j for j in cfg["scrape_configs"] if j["job_name"] == "chimera"]
    assert jobs, "prometheus.yml lost its chimera job"
    for sd in jobs[0]["file_sd_configs"]:
        sd["files"] = [str(sd_dir / "*.json")]
        sd["refresh_interval"] = "1s"
    cfg["scrape_configs"] = jobs  # no Pushgateway here: its copies would double the series
    path = tmp / "prometheus.yml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def wait_for_samples(prom, job_proc, min_samples=4, timeout=45):
    """Until both ranks have min_samples scrapes of chimera_steps_total (or the job ended)."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        counts = {r["metric"].get("rank"): float(r["value"][1]) for r in
                  prom.query(f'count_over_time(chimera_steps_total{{job="{JOB}"}}[1m])')}
        if len(counts) == 2 and min(counts.values()) >= min_samples:
            return
        if job_proc.poll() is not None:
            return
        time.sleep(0.5)
    raise AssertionError(f"Prometheus did not scrape both ranks {min_samples} times in {timeout} s")


# --- the scraped run -----------------------------------------------------------

@pytest.fixture(scope="module")
def run():
    tmp = Path(tempfile.mkdtemp(prefix="chimera-prom-"))
    sd_dir = tmp / "sd"
    sd_dir.mkdir()
    prom_proc = job = None
    try:
        prom_port = free_port()
        prom_proc = subprocess.Popen(
            ["prometheus", f"--config.file={prometheus_config(tmp, sd_dir)}",
             f"--storage.tsdb.path={tmp / 'data'}", f"--web.listen-address=127.0.0.1:{prom_port}",
             "--log.level=warn"],
            stdout=open(tmp / "prometheus.log", "w"), stderr=subprocess.STDOUT, start_new_session=True)
        prom = Prometheus(prom_port)
        wait_http(f"{prom.url}/-/ready", prom_proc, "prometheus")

        base_port = free_port(consecutive=2)
        sd_file = sd_dir / f"{JOB}.json"
        stop_file = tmp / "stop"
        argv, env = scraped_job(base_port, sd_file, stop_file)
        start = time.time()
        job = subprocess.Popen(argv, env=env, stdout=open(tmp / "job.log", "w"), stderr=subprocess.STDOUT,
                               start_new_session=True)
        wait_for_samples(prom, job)
        # While the ranks still serve: their /metrics text, for promtool.
        targets = [t for group in json.loads(sd_file.read_text()) for t in group["targets"]]
        exposition = {t: http_get(f"http://{t}/metrics") for t in targets} if job.poll() is None else {}
        at = time.time()  # queries are evaluated here, before the ranks' series go stale
        stop_file.touch()
        rc = job.wait(timeout=30)
        assert rc == 0, f"scraped job failed ({rc}):\n" + (tmp / "job.log").read_text()[-3000:]
        yield dict(prom=prom, at=at, start=start, sd_file=sd_file, exposition=exposition, tmp=tmp)
    finally:
        stop(job)
        stop(prom_proc)
        shutil.rmtree(tmp, ignore_errors=True)


def test_both_ranks_scraped_with_increasing_steps(run):
    prom, at = run["prom"], run["at"]
    series = prom.api("query_range", query=f'chimera_steps_total{{job="{JOB}"}}',
                      start=f"{run['start']:.3f}", end=f"{at:.3f}", step="1")["result"]
    by_rank = {s["metric"]["rank"]: [float(v) for _, v in s["values"]] for s in series}
    assert sorted(by_rank) == ["0", "1"], series
    for rank, values in by_rank.items():
        assert len(values) >= 3, (rank, values)
        assert values == sorted(values), f"rank {rank} steps went down: {values}"
        assert values[-1] > values[0], f"rank {rank} made no steps: {values}"
    for s in series:
        assert s["metric"]["stage"] == "teacher" and s["metric"]["host"], s["metric"]


def test_loss_components_for_both_ranks(run):
    result = run["prom"].query(f'chimera_loss{{job="{JOB}"}}', at=run["at"])
    seen = {(r["metric"]["rank"], r["metric"]["component"]) for r in result}
    assert {("0", "total"), ("1", "total"), ("0", "rpe"), ("1", "rpe")} <= seen, seen


def test_targets_come_from_rank0_file_sd(run):
    groups = json.loads(run["sd_file"].read_text())
    assert [g["labels"]["rank"] for g in groups] == ["0", "1"]
    assert all(g["labels"]["job"] == JOB and g["labels"]["stage"] == "teacher" for g in groups)
    up = run["prom"].query(f'up{{job="{JOB}"}}', at=run["at"])
    assert sorted((r["metric"]["rank"], r["value"][1]) for r in up) == [("0", "1"), ("1", "1")], up


def test_promtool_check_metrics_accepts_what_ranks_serve(run):
    assert len(run["exposition"]) == 2, "the ranks ended before their /metrics could be read"
    required = ["chimera_steps_total", "chimera_samples_total", "chimera_loss", "chimera_learning_rate",
                "chimera_grad_norm", "chimera_step_duration_seconds_bucket", "chimera_data_wait_seconds_total",
                "chimera_allreduce_exposed_seconds_total", "chimera_throughput_frames_per_second",
                "chimera_mfu_ratio", "chimera_gpu_memory_bytes", "chimera_bad_steps_total",
                "chimera_cache_targets_total", "chimera_cache_build_targets_total",
                "chimera_checkpoint_duration_seconds", "chimera_checkpoint_last_success_timestamp_seconds",
                "chimera_last_progress_timestamp_seconds", "chimera_eval_accuracy"]
    for target, text in run["exposition"].items():
        missing = [n for n in required if not re.search(rf"^{n}{{", text, re.M)]
        assert not missing, f"{target} does not serve {missing}"
        p = subprocess.run(["promtool", "check", "metrics"], input=text, capture_output=True, text=True)
        assert p.returncode == 0, f"{target}: promtool check metrics:\n{p.stdout}{p.stderr}"


def dashboard_exprs():
    dash = json.loads((MONITORING / "grafana" / "chimera-training.json").read_text())
    for panel in dash["panels"]:
        for target in panel.get("targets", []):
            yield panel["title"], target["expr"]


def grafana_to_promql(expr):
    """What Grafana sends for 'job = this run, stage and rank = All'."""
    expr = expr.replace("$__rate_interval", "10s")
    expr = expr.replace('"$job"', f'"{JOB}"')  # JOB has no regex metacharacters
    return re.sub(r"\$\{?(stage|rank)\}?", ".*", expr)


def test_every_dashboard_query_returns_data(run):
    prom, at = run["prom"], run["at"]
    empty = []
    exprs = list(dashboard_exprs())
    assert len(exprs) >= 15
    for title, expr in exprs:
        promql = grafana_to_promql(expr)
        assert "$" not in promql, f"unsubstituted variable in {title}: {promql}"
        if not prom.query(promql, at=at):
            empty.append(f"{title}: {promql}")
    assert not empty, "dashboard queries without data:\n" + "\n".join(empty)


def test_alert_rules_load_and_evaluate(run):
    groups = run["prom"].api("rules")["groups"]
    rules = [r for g in groups for r in g["rules"]]
    names = {r["name"] for r in rules}
    assert {"ChimeraNoProgress", "ChimeraBadSteps", "ChimeraCheckpointStale", "ChimeraStraggler",
            "ChimeraRankDown", "chimera:step_busy_seconds:mean5m"} <= names, names
    bad = [(r["name"], r.get("lastError")) for r in rules if r.get("health") != "ok"]
    assert not bad, bad
    busy = run["prom"].query(f'chimera:step_busy_seconds:mean5m{{job="{JOB}"}}', at=run["at"])
    assert len(busy) == 2, busy


# --- Pushgateway ----------------------------------------------------------------

def test_pushes_reach_a_real_pushgateway():
    binary = shutil.which("prometheus-pushgateway")
    assert binary, "prometheus-pushgateway missing: scripts/setup.sh installs it"
    tmp = Path(tempfile.mkdtemp(prefix="chimera-pgw-"))
    gw = None
    try:
        port = free_port()
        # Debian's default persists to /var/lib/prometheus: keep this one's state in tmp.
        gw = subprocess.Popen([binary, f"--web.listen-address=127.0.0.1:{port}", "--log.level=warn",
                               f"--persistence.file={tmp / 'pgw.data'}"],
                              stdout=open(tmp / "pgw.log", "w"), stderr=subprocess.STDOUT, start_new_session=True)
        wait_http(f"http://127.0.0.1:{port}/-/ready", gw, "pushgateway")
        env = dict(os.environ, CHIMERA_MONITORING_PORT=str(free_port()), CHIMERA_MONITORING_JOB=JOB + "-push",
                   CHIMERA_MONITORING_PUSHGATEWAY=f"127.0.0.1:{port}", CHIMERA_MONITORING_PUSH_EVERY_S="0.2",
                   CHIMERA_FAKE_RANK_SECONDS="1.0")
        p = subprocess.run(fake_rank_argv(), env=env, capture_output=True, text=True, timeout=60)
        assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
        text = http_get(f"http://127.0.0.1:{port}/metrics")
        steps = [line for line in text.splitlines() if line.startswith("chimera_steps_total{")]
        assert steps, text[:3000]
        line = steps[0]
        for label in (f'job="{JOB}-push"', 'rank="0"', 'stage="teacher"'):
            assert label in line, line
        assert float(line.rsplit(" ", 1)[1]) > 5, "the final push carries the last count"
        assert re.search(r'push_failure_time_seconds\{[^}]*\} 0', text), "no failed push"
        assert "monitoring: push" not in p.stderr, p.stderr
    finally:
        stop(gw)
        shutil.rmtree(tmp, ignore_errors=True)
