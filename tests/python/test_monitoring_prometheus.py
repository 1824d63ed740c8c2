"""Monitoring end to end with the real tools: a real Prometheus server discovers
a real 2-rank `chimera train-teacher` run under mpirun through rank 0's file-SD
JSON, scrapes it, evaluates our alert rules on it; `promtool check metrics`
accepts what the ranks serve; a real Pushgateway receives pushes.

A teacher run has no cache or eval metrics, so the Grafana dashboard's queries
(cache hit rate, eval accuracy, ...) are answered from a second job scraped by
the same Prometheus: the stand-in rank of tests/monitoring/fake_rank_test.cpp,
which fills every metric the dashboard plots (`stand_in_job()`).

Everything binds to 127.0.0.1 on free ports, lives in a temp dir, and is
stopped in `finally` blocks. Without the prometheus / promtool / prometheus-pushgateway
binaries (GPU nodes) the tests skip, saying so, unless CHIMERA_REQUIRE_TOOLS=1 (CI), where
they fail (tests/python/external_tools.py).
"""
import contextlib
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

from external_tools import need_tools

SOURCE = Path(os.environ.get("CHIMERA_SOURCE_DIR", Path(__file__).resolve().parents[2]))
MONITORING = SOURCE / "monitoring"
MPI_ENV = {"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
           "OMPI_MCA_rmaps_base_oversubscribe": "1", "OMPI_MCA_btl": "self,vader,tcp",
           "OMPI_MCA_btl_vader_single_copy_mechanism": "none"}
JOB = f"chimera-e2e-{os.getpid()}"            # the real train-teacher run
STAND_IN_JOB = f"chimera-e2e-fake-{os.getpid()}"  # the stand-in, for the dashboard queries
SCRAPE_S = 1
CHIMERA = os.environ.get("CHIMERA_BIN", str(SOURCE / "build" / "chimera"))
TINY = SOURCE / "configs" / "tiny.yaml"
MPIRUN = shutil.which("mpirun") or "mpirun"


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


def scraped_job(base_port, sd_file):
    """argv and env of the real 2-rank job, run in a folder holding the simulated tiny
    train split: `chimera train-teacher` on configs/tiny.yaml, serving /metrics on
    base_port + local rank, rank 0 writing sd_file. It trains until the test sends mpirun
    SIGUSR1, which it forwards: the ranks checkpoint and exit with 75 (train.max_minutes
    ends it otherwise). Checkpoints every 10 steps give the checkpoint metrics values early."""
    argv = [MPIRUN, "--oversubscribe", "-np", "2", CHIMERA, "train-teacher", "--config", str(TINY),
            "train.steps=100000", "train.max_minutes=1.5", "train.log_every=50", "train.out=runs/teacher",
            "checkpoint.every_steps=10", "checkpoint.keep=1", "monitoring.enabled=true",
            f"monitoring.port={base_port}", f"monitoring.sd_file={sd_file}", f"monitoring.job={JOB}"]
    return argv, dict(os.environ, **MPI_ENV)


def stand_in_job(base_port, sd_file, stop_file):
    """The stand-in 2-rank job (FakeTrainingRank.DISABLED_Run): every metric the
    dashboard plots, cache and eval ones included. It runs until stop_file exists."""
    argv = [MPIRUN, "--oversubscribe", "-np", "2"] + fake_rank_argv()
    env = dict(os.environ, **MPI_ENV, CHIMERA_MONITORING_PORT=str(base_port),
               CHIMERA_MONITORING_SD_FILE=str(sd_file), CHIMERA_MONITORING_JOB=STAND_IN_JOB,
               CHIMERA_FAKE_RANK_STOP_FILE=str(stop_file), CHIMERA_FAKE_RANK_SECONDS="60")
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


def prometheus_config(tmp, sd_dir, gateway=None):
    """The shipped scrape config, with test intervals and paths: the chimera job reading our SD
    folder, and the Pushgateway job pointed at `gateway` (without one the job is left out: its
    copies of the pushed series would double them)."""
    cfg = yaml.safe_load((MONITORING / "prometheus" / "prometheus.yml").read_text())
    cfg["global"].update(scrape_interval=f"{SCRAPE_S}s", scrape_timeout=f"{SCRAPE_S}s",
                         evaluation_interval=f"{SCRAPE_S}s")
    cfg["rule_files"] = [str(MONITORING / "prometheus" / f) for f in cfg["rule_files"]]
    jobs = {j["job_name"]: j for j in cfg["scrape_configs"]}
    assert "chimera" in jobs, "prometheus.yml lost its chimera job"
    for sd in jobs["chimera"]["file_sd_configs"]:
        sd["files"] = [str(sd_dir / "*.json")]
        sd["refresh_interval"] = "1s"
    if gateway:
        jobs["chimera-pushgateway"]["static_configs"] = [{"targets": [gateway]}]
        cfg["scrape_configs"] = [jobs["chimera"], jobs["chimera-pushgateway"]]
    else:
        cfg["scrape_configs"] = [jobs["chimera"]]
    path = tmp / "prometheus.yml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def start_prometheus(tmp, config):
    """A real Prometheus on a free loopback port with its data in tmp; (process, client) once ready."""
    port = free_port()
    proc = subprocess.Popen(
        ["prometheus", f"--config.file={config}", f"--storage.tsdb.path={tmp / 'data'}",
         f"--web.listen-address=127.0.0.1:{port}", "--log.level=warn"],
        stdout=open(tmp / "prometheus.log", "w"), stderr=subprocess.STDOUT, start_new_session=True)
    prom = Prometheus(port)
    wait_http(f"{prom.url}/-/ready", proc, "prometheus")
    return proc, prom


def wait_for_samples(prom, job, job_proc, log, min_samples=4, timeout=45):
    """Until both ranks of `job` have min_samples scrapes of chimera_steps_total."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        counts = {r["metric"].get("rank"): float(r["value"][1]) for r in
                  prom.query(f'count_over_time(chimera_steps_total{{job="{job}"}}[1m])')}
        if len(counts) == 2 and min(counts.values()) >= min_samples:
            return
        if job_proc.poll() is not None:
            raise AssertionError(f"{job} ended ({job_proc.returncode}) before it was scraped:\n" +
                                 log.read_text()[-3000:])
        time.sleep(0.5)
    raise AssertionError(f"Prometheus did not scrape both ranks of {job} {min_samples} times in {timeout} s:\n" +
                         log.read_text()[-3000:])


def wait_for_series(prom, expr, n, job_proc, log, timeout=30):
    """Until `expr` returns n series."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        if len(prom.query(expr)) == n:
            return
        if job_proc.poll() is not None:
            break
        time.sleep(0.5)
    raise AssertionError(f"{expr} did not return {n} series:\n" + log.read_text()[-3000:])


def serving(sd_file):
    """{endpoint: /metrics text} of every target listed in sd_file."""
    targets = [t for group in json.loads(sd_file.read_text()) for t in group["targets"]]
    return {t: http_get(f"http://{t}/metrics") for t in targets}


# --- the scraped runs ------------------------------------------------------------

@pytest.fixture(scope="module")
def run():
    # Every test of the scraped runs needs a Prometheus server, the promtool ones promtool too.
    need_tools("prometheus", "promtool")
    tmp = Path(tempfile.mkdtemp(prefix="chimera-prom-"))
    sd_dir = tmp / "sd"
    sd_dir.mkdir()
    prom_proc = job = stand_in = None
    try:
        sim = subprocess.run([CHIMERA, "simulate", "--config", str(TINY), "data.split=train"], cwd=tmp,
                             capture_output=True, text=True, timeout=120)
        assert sim.returncode == 0, sim.stdout[-2000:] + sim.stderr[-2000:]
        prom_proc, prom = start_prometheus(tmp, prometheus_config(tmp, sd_dir))

        sd_file, stand_in_sd = sd_dir / f"{JOB}.json", sd_dir / f"{STAND_IN_JOB}.json"
        job_log, stand_in_log = tmp / "job.log", tmp / "stand_in.log"
        stop_file = tmp / "stop"
        ports = free_port(consecutive=4)  # 2 for each job
        start = time.time()
        argv, env = scraped_job(ports, sd_file)
        job = subprocess.Popen(argv, env=env, cwd=tmp, stdout=open(job_log, "w"), stderr=subprocess.STDOUT,
                               start_new_session=True)
        argv, env = stand_in_job(ports + 2, stand_in_sd, stop_file)
        stand_in = subprocess.Popen(argv, env=env, stdout=open(stand_in_log, "w"), stderr=subprocess.STDOUT,
                                    start_new_session=True)
        wait_for_samples(prom, JOB, job, job_log)
        wait_for_series(prom, f'chimera_checkpoint_last_success_timestamp_seconds{{job="{JOB}"}} > 0', 2, job, job_log)
        wait_for_samples(prom, STAND_IN_JOB, stand_in, stand_in_log)
        # While the ranks still serve: the SD file and their /metrics text, for promtool.
        sd_groups = json.loads(sd_file.read_text())
        exposition, stand_in_exposition = serving(sd_file), serving(stand_in_sd)
        at = time.time()  # queries are evaluated here, before the ranks' series go stale
        job.send_signal(signal.SIGUSR1)  # mpirun forwards it: checkpoint and exit 75
        stop_file.touch()
        rc = job.wait(timeout=60)
        log = job_log.read_text()
        assert rc == 75 and "stopped with a checkpoint" in log, f"train-teacher ended with {rc}:\n{log[-3000:]}"
        rc = stand_in.wait(timeout=30)
        assert rc == 0, f"stand-in job failed ({rc}):\n" + stand_in_log.read_text()[-3000:]
        yield dict(prom=prom, at=at, start=start, sd_file=sd_file, sd_groups=sd_groups, exposition=exposition,
                   stand_in_exposition=stand_in_exposition, tmp=tmp)
    finally:
        stop(job)
        stop(stand_in)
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
    # Data parallel: both ranks take every step (scraped at slightly different moments).
    assert abs(by_rank["0"][-1] - by_rank["1"][-1]) <= 0.5 * by_rank["0"][-1], by_rank
    for s in series:
        assert s["metric"]["stage"] == "teacher" and s["metric"]["host"], s["metric"]
    samples = prom.query(f'chimera_samples_total{{job="{JOB}"}}', at=at)
    assert len(samples) == 2 and all(float(r["value"][1]) > 0 for r in samples), samples


def test_loss_components_for_both_ranks(run):
    result = run["prom"].query(f'chimera_loss{{job="{JOB}"}}', at=run["at"])
    seen = {(r["metric"]["rank"], r["metric"]["component"]) for r in result}
    # The teacher's L_RPE + L_MIM (no distillation term).
    assert {(r, c) for r in "01" for c in ("total", "rpe", "mim")} <= seen, seen
    assert "dist" not in {c for _, c in seen}, seen
    for r in result:
        value = float(r["value"][1])
        assert value == value and 0 < value < 1e3, r  # finite, a real loss
    lr = run["prom"].query(f'chimera_learning_rate{{job="{JOB}"}}', at=run["at"])
    assert len(lr) == 2 and all(float(r["value"][1]) > 0 for r in lr), lr


def test_targets_come_from_rank0_file_sd(run):
    groups = run["sd_groups"]
    assert [g["labels"]["rank"] for g in groups] == ["0", "1"]
    assert all(g["labels"]["job"] == JOB and g["labels"]["stage"] == "teacher" for g in groups)
    targets = [t for g in groups for t in g["targets"]]
    assert len(targets) == 2 and sorted(run["exposition"]) == sorted(targets), targets
    ports = sorted(int(t.rsplit(":", 1)[1]) for t in targets)
    assert ports[1] == ports[0] + 1, targets  # monitoring.port + local rank
    up = run["prom"].query(f'up{{job="{JOB}"}}', at=run["at"])
    assert sorted((r["metric"]["rank"], r["value"][1]) for r in up) == [("0", "1"), ("1", "1")], up
    hosts = {r["metric"]["instance"] for r in up}
    assert hosts == set(targets), (hosts, targets)
    # Stopped with a checkpoint (exit 75): rank 0 took the targets down, nothing is left to
    # fail its scrapes and page (ChimeraRankDown) while the job waits to be requeued.
    assert not run["sd_file"].exists(), run["sd_file"].read_text()


# What a teacher run serves with values (cache and eval metrics are the other stages').
TRAINING_METRICS = ["chimera_steps_total", "chimera_samples_total", "chimera_loss", "chimera_learning_rate",
                    "chimera_grad_norm", "chimera_step_duration_seconds_bucket", "chimera_data_wait_seconds_total",
                    "chimera_allreduce_exposed_seconds_total", "chimera_throughput_frames_per_second",
                    "chimera_bad_steps_total", "chimera_checkpoint_duration_seconds",
                    "chimera_checkpoint_last_success_timestamp_seconds", "chimera_last_progress_timestamp_seconds"]
ALL_METRICS = TRAINING_METRICS + ["chimera_mfu_ratio", "chimera_gpu_memory_bytes", "chimera_cache_targets_total",
                                  "chimera_cache_build_targets_total", "chimera_eval_accuracy"]


def check_exposition(exposition, required):
    assert len(exposition) == 2, "the ranks ended before their /metrics could be read"
    for target, text in exposition.items():
        missing = [n for n in required if not re.search(rf"^{n}{{", text, re.M)]
        assert not missing, f"{target} does not serve {missing}"
        p = subprocess.run(["promtool", "check", "metrics"], input=text, capture_output=True, text=True)
        assert p.returncode == 0, f"{target}: promtool check metrics:\n{p.stdout}{p.stderr}"


def test_promtool_check_metrics_accepts_what_ranks_serve(run):
    check_exposition(run["exposition"], TRAINING_METRICS)
    for text in run["exposition"].values():
        assert re.search(r'^chimera_steps_total\{[^}]*stage="teacher"', text, re.M), text[:2000]


def test_promtool_check_metrics_accepts_the_stand_in(run):
    check_exposition(run["stand_in_exposition"], ALL_METRICS)


def dashboard_exprs():
    dash = json.loads((MONITORING / "grafana" / "chimera-training.json").read_text())
    for panel in dash["panels"]:
        for target in panel.get("targets", []):
            yield panel["title"], target["expr"]


def grafana_to_promql(expr, job):
    """What Grafana sends for 'job = this run, stage and rank = All'."""
    expr = expr.replace("$__rate_interval", "10s")
    expr = expr.replace('"$job"', f'"{job}"')  # job names here have no regex metacharacters
    return re.sub(r"\$\{?(stage|rank)\}?", ".*", expr)


def test_every_dashboard_query_returns_data(run):
    # Against the stand-in, which reports everything a GPU run would (MFU, GPU memory).
    # Panels of finished stages have no data while it runs; test_monitoring_dashboard.py
    # checks every panel against real runs.
    prom, at = run["prom"], run["at"]
    empty = []
    exprs = [(t, e) for t, e in dashboard_exprs() if "chimera_run_finished_timestamp_seconds" not in e]
    assert len(exprs) >= 15
    for title, expr in exprs:
        promql = grafana_to_promql(expr, STAND_IN_JOB)
        assert "$" not in promql, f"unsubstituted variable in {title}: {promql}"
        if not prom.query(promql, at=at):
            empty.append(f"{title}: {promql}")
    assert not empty, "dashboard queries without data:\n" + "\n".join(empty)


def test_dashboard_training_panels_show_the_real_run(run):
    # The panels a teacher run feeds (loss, LR, steps, step time) have data for it too.
    prom, at = run["prom"], run["at"]
    fed = [(title, expr) for title, expr in dashboard_exprs()
           if re.search(r"chimera_(loss|learning_rate|steps_total|step_duration_seconds)\b", expr)]
    assert len(fed) >= 3, fed
    empty = [title for title, expr in fed if not prom.query(grafana_to_promql(expr, JOB), at=at)]
    assert not empty, empty


def test_alert_rules_load_and_evaluate(run):
    prom, at = run["prom"], run["at"]
    groups = prom.api("rules")["groups"]
    rules = [r for g in groups for r in g["rules"]]
    names = {r["name"] for r in rules}
    assert {"ChimeraNoProgress", "ChimeraBadSteps", "ChimeraCheckpointStale", "ChimeraStraggler",
            "ChimeraRankDown", "chimera:step_busy_seconds:mean5m"} <= names, names
    bad = [(r["name"], r.get("lastError")) for r in rules if r.get("health") != "ok"]
    assert not bad, bad
    # The recording rule was evaluated on the real run's series...
    busy = prom.query(f'chimera:step_busy_seconds:mean5m{{job="{JOB}"}}', at=at)
    assert len(busy) == 2 and all(float(r["value"][1]) > 0 for r in busy), busy
    # ...and so were the alerts' expressions: progress seconds ago, far from the hang alert's 10 min.
    age = prom.query(f'time() - chimera_last_progress_timestamp_seconds{{job="{JOB}"}}', at=at)
    assert len(age) == 2 and all(float(r["value"][1]) < 60 for r in age), age
    # While the run trains, none of our alerts fires for it, and the hang, NaN, rank-down and
    # straggler alerts are not even pending. (ChimeraCheckpointStale may be pending: here the
    # expected interval is 10 steps of a fraction of a second, and one checkpoint write on a
    # loaded machine can take about that long; its `for: 5m` is what keeps it from firing.)
    alerts = prom.query(f'ALERTS{{job="{JOB}"}}', at=at)
    assert not [a for a in alerts if a["metric"]["alertstate"] == "firing"], alerts
    pending = {a["metric"]["alertname"] for a in alerts}
    assert not pending & {"ChimeraNoProgress", "ChimeraBadSteps", "ChimeraRankDown", "ChimeraStraggler"}, alerts
    no_progress = next(r for r in rules if r["name"] == "ChimeraNoProgress")
    assert no_progress["state"] == "inactive", no_progress


# --- Pushgateway ----------------------------------------------------------------

@contextlib.contextmanager
def pushgateway():
    """A real Pushgateway on a free port; yields its host:port."""
    need_tools("prometheus-pushgateway")
    binary = shutil.which("prometheus-pushgateway")
    tmp = Path(tempfile.mkdtemp(prefix="chimera-pgw-"))
    gw = None
    try:
        port = free_port()
        # Debian's default persists to /var/lib/prometheus: keep this one's state in tmp.
        gw = subprocess.Popen([binary, f"--web.listen-address=127.0.0.1:{port}", "--log.level=warn",
                               f"--persistence.file={tmp / 'pgw.data'}"],
                              stdout=open(tmp / "pgw.log", "w"), stderr=subprocess.STDOUT, start_new_session=True)
        wait_http(f"http://127.0.0.1:{port}/-/ready", gw, "pushgateway")
        yield f"127.0.0.1:{port}"
    finally:
        stop(gw)
        shutil.rmtree(tmp, ignore_errors=True)


def pushed_samples(gateway, metric):
    """[(labels text, value)] of `metric` as the Pushgateway serves it."""
    text = http_get(f"http://{gateway}/metrics")
    return [(m.group(1), float(m.group(2)))
            for m in re.finditer(rf"^{metric}\{{([^}}]*)\}} (\S+)$", text, re.MULTILINE)]


def test_pushes_reach_a_real_pushgateway():
    with pushgateway() as gateway:
        env = dict(os.environ, CHIMERA_MONITORING_PORT=str(free_port()), CHIMERA_MONITORING_JOB=JOB + "-push",
                   CHIMERA_MONITORING_PUSHGATEWAY=gateway, CHIMERA_MONITORING_PUSH_EVERY_S="0.2",
                   CHIMERA_FAKE_RANK_SECONDS="1.0")
        p = subprocess.run(fake_rank_argv(), env=env, capture_output=True, text=True, timeout=60)
        assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
        steps = pushed_samples(gateway, "chimera_steps_total")
        assert steps, http_get(f"http://{gateway}/metrics")[:3000]
        labels, value = steps[0]
        for label in (f'job="{JOB}-push"', 'rank="0"', 'stage="teacher"'):
            assert label in labels, labels
        assert value > 5, "the final push carries the last count"
        assert re.search(r'push_failure_time_seconds\{[^}]*\} 0', http_get(f"http://{gateway}/metrics")), \
            "no failed push"
        assert "monitoring: push" not in p.stderr, p.stderr


def test_cache_build_pushes_the_number_of_targets_it_wrote(tmp_path):
    """The real `chimera build-cache`: its final push counts exactly the targets in its shard."""
    def chimera(*args):
        p = subprocess.run([CHIMERA, *map(str, args)], cwd=tmp_path, capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    chimera("simulate", "--config", TINY, "data.split=train")
    chimera("train-teacher", "--config", TINY, "train.steps=2", "train.out=teacher")
    with pushgateway() as gateway:
        chimera("build-cache", "--config", TINY, "distill.teacher_checkpoint=teacher", "cache.out=cache",
                "monitoring.enabled=true", f"monitoring.pushgateway={gateway}", f"monitoring.port={free_port()}",
                "monitoring.next_free_port=true", f"monitoring.job={JOB}-cache")
        pushed = pushed_samples(gateway, "chimera_cache_build_targets_total")
    import h5py  # only this test reads the cache
    with h5py.File(tmp_path / "cache" / "shard-00000-of-00001.h5", "r") as f:
        written = f["targets"].shape[0]
    assert written > 0
    assert len(pushed) == 1, pushed
    labels, value = pushed[0]
    for label in (f'job="{JOB}-cache"', 'rank="0"', 'stage="cache"'):
        assert label in labels, labels
    assert value == written
