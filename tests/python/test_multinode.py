"""Multi-node on one machine: two network namespaces are two hosts, nodea and nodeb (netns_hosts.py:
own addresses and host names, a bridge between them, nothing else reachable; files shared).

- mpirun across hosts: `launch/mpirun.sh -H nodea:2,nodeb:2 --ppn 2` started on nodea, OpenMPI's
  daemon started on nodeb by tests/multinode/enter_host.sh (standing in for ssh): the tiny teacher
  and student on 4 ranks give the parameters of 1 rank; local ranks and metrics ports per host;
- monitoring: rank 0's file-SD lists every host's exporters by host name, a real Prometheus on
  nodea scrapes all four (up = 1);
- a lost host (its ranks killed, or its link taken down mid-run): the others end in time, naming
  the lost ranks and host, and `checkpoint.resume=auto` continues exactly;
- SLURM on two nodes (tests/slurm/cluster.sh: slurmctld on nodea, one slurmd per host, NodeAddr
  its namespace's address): `sbatch -N 2` of launch/slurm/ equals 1 rank, SIGUSR1 preemption
  requeues and resumes on both nodes, launch/slurm/pipeline.sh chains its jobs.

Skips, saying why, where network namespaces cannot be made (not root, no `ip netns`); a missing
mpirun / prometheus / SLURM fails under CHIMERA_REQUIRE_TOOLS=1 (external_tools.py).
"""
import json
import os
import re
import signal
import subprocess
import time
import urllib.parse
from pathlib import Path

import pytest

from conftest import CHIMERA_BIN, SOURCE_DIR, run_chimera
from external_tools import need_tools
from netns_hosts import ENTER_HOST, NetnsHosts, netns_unavailable
from test_monitoring_prometheus import Prometheus, prometheus_config, stop
from test_slurm_jobs import CLUSTER, SLURM_DIR, Cluster, batch_log, checkpoint_step, \
    check_preempted_and_resumed, has_checkpoint, rank_log, submit, wait_for
from test_training import EQUIVALENCE, max_abs_diff, wait_for_line

MPIRUN_SH = SOURCE_DIR / "launch" / "mpirun.sh"
TINY = SOURCE_DIR / "configs" / "tiny.yaml"
HOSTS = ["nodea", "nodeb"]
HEAD = "nodea"
PER_HOST = 2
METRICS_PORT = 19300  # the same on every host: each namespace has its own ports
LAYOUT = [(r, HOSTS[r // PER_HOST], r % PER_HOST) for r in range(len(HOSTS) * PER_HOST)]  # rank, host, local


@pytest.fixture(scope="module")
def hosts(tmp_path_factory):
    reason = netns_unavailable()
    if reason:
        pytest.skip(reason)
    need_tools("mpirun")
    with NetnsHosts(HOSTS, tmp_path_factory.mktemp("netns")) as h:
        yield h


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """The tiny train split (datasets/), and logs/ for the ranks' logs."""
    root = tmp_path_factory.mktemp("multinode")
    result = run_chimera("simulate", "--config", TINY, "data.split=train", cwd=root)
    assert result.returncode == 0, result.stderr
    (root / "logs").mkdir()
    return root


def mpi_env(hosts, log_dir):
    """What mpirun on the head needs to start ranks on both hosts, and only over their network."""
    return {**hosts.env, "OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
            "OMPI_MCA_plm_rsh_agent": str(ENTER_HOST),  # "ssh" into a namespace
            "OMPI_MCA_plm_rsh_no_tree_spawn": "1",
            "OMPI_MCA_oob_tcp_if_include": hosts.cidr, "OMPI_MCA_btl_tcp_if_include": hosts.cidr,
            "OMPI_MCA_btl": "self,vader,tcp", "OMPI_MCA_btl_vader_single_copy_mechanism": "none",
            "CHIMERA_LOG_DIR": str(log_dir), "CHIMERA_BIN": CHIMERA_BIN}


def across_hosts(hosts, work, stage, *args, log="logs/mpirun", hostfile=False):
    """argv and env of `launch/mpirun.sh -H nodea:2,nodeb:2 --ppn 2 -- STAGE --config tiny ARGS`
    (with `hostfile`: --hostfile FILE, a line "HOST slots=2" per host)."""
    if hostfile:
        path = work / "hosts.txt"
        path.write_text("".join(f"{h} slots={PER_HOST}\n" for h in HOSTS))
        where = ["--hostfile", path]
    else:
        where = ["-H", ",".join(f"{h}:{PER_HOST}" for h in HOSTS)]
    argv = [MPIRUN_SH, *where, "--ppn", PER_HOST, "--", stage, "--config", TINY, *args]
    return argv, mpi_env(hosts, work / log)


def run_across_hosts(hosts, work, stage, *args, log="logs/mpirun", timeout=300, hostfile=False):
    argv, env = across_hosts(hosts, work, stage, *args, log=log, hostfile=hostfile)
    p = hosts.run(HEAD, argv, env=env, cwd=work, timeout=timeout)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    return p


def popen_across_hosts(hosts, work, stage, *args, log="logs/mpirun"):
    argv, env = across_hosts(hosts, work, stage, *args, log=log)
    return hosts.popen(HEAD, argv, env=env, cwd=work, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                       text=True, start_new_session=True)


def one_rank(work, stage, *args):
    p = run_chimera(stage, "--config", TINY, *args, cwd=work)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]


def world_lines(log_dir):
    """rank -> (host, local rank, local size) from each rank's world line (launch/rank.sh)."""
    seen = {}
    for log in Path(log_dir).glob("rank-*.log"):
        for m in re.finditer(r"host=(\S+) rank=(\d+)/\d+ local_rank=(\d+)/(\d+)", log.read_text()):
            seen[int(m.group(2))] = (m.group(1), int(m.group(3)), int(m.group(4)))
    return seen


def exporters():
    return {f"{h}:{METRICS_PORT + local}" for _, h, local in LAYOUT}


# --- the fixture itself -------------------------------------------------------------------------

def test_each_host_has_its_own_name_address_and_only_the_shared_link(hosts):
    for h in HOSTS:
        p = hosts.run(h, "hostname; ip -o -4 addr show | awk '{print $2, $4}'; getent hosts " + " ".join(HOSTS))
        assert p.returncode == 0, p.stderr
        lines = p.stdout.splitlines()
        assert lines[0] == h
        assert sorted(lines[1:3]) == sorted(["lo 127.0.0.1/8", f"eth0 {hosts.addr[h]}/24"]), p.stdout
        resolved = {parts[1]: parts[0] for parts in map(str.split, lines[3:])}
        assert resolved == {n: hosts.addr[n] for n in HOSTS}, p.stdout
        # No route off the bridge: the machine's own network is out of reach.
        assert hosts.run(h, "ip route get 1.1.1.1").returncode != 0


def test_the_hosts_are_removed_after_a_failure(hosts, tmp_path):
    made = []
    with pytest.raises(RuntimeError, match="a failing test"):
        with NetnsHosts(["x1", "x2"], tmp_path, suffix="f") as extra:
            made = [*extra.netns.values(), extra.switch]
            sleeper = extra.popen("x1", ["sleep", "600"])
            wait_for(lambda: extra.pids_of("x1", "sleep"), timeout=10, what="the sleeper")
            raise RuntimeError("a failing test")
    assert sleeper.wait(timeout=10) == -signal.SIGKILL  # killed with its namespace
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert not [ns for ns in made if ns in listed], listed
    assert not [ns for ns in made if Path("/etc/netns", ns).exists()]
    links = subprocess.run(["ip", "-o", "link"], capture_output=True, text=True).stdout
    assert extra.switch[:-3] not in links, links  # no veth left in the machine's namespace


# --- mpirun across hosts ----------------------------------------------------------------------

def test_teacher_and_student_on_two_hosts_equal_one_rank(hosts, work):
    common = ["train.steps=3", "train.batch_size=4", *EQUIVALENCE]
    one_rank(work, "train-teacher", *common, "train.out=runs/teacher-1")
    monitoring = ["monitoring.enabled=true", "monitoring.bind=0.0.0.0", f"monitoring.port={METRICS_PORT}"]
    p = run_across_hosts(hosts, work, "train-teacher", *common, *monitoring, "train.out=runs/teacher-4",
                         log="logs/teacher-4")
    assert max_abs_diff(work, "runs/teacher-1", "runs/teacher-4") <= 1e-5
    # Two ranks per host, local ranks 0 and 1 on each; every rank served its metrics on its host at
    # the base port plus its local rank (the same ports on both hosts).
    assert world_lines(work / "logs" / "teacher-4") == {r: (h, local, PER_HOST) for r, h, local in LAYOUT}
    served = re.search(r"monitoring: /metrics served at (.*)", p.stdout + p.stderr)
    assert served and served.group(1).split(", ") == [f"{h}:{METRICS_PORT + local}" for _, h, local in LAYOUT]

    student = ["distill.teacher=live", "distill.teacher_checkpoint=runs/teacher-1", *common]
    one_rank(work, "distill", *student, "distill.out=runs/student-1")
    # The student from a host file (the other documented way to name the hosts).
    run_across_hosts(hosts, work, "distill", *student, "distill.out=runs/student-4", log="logs/student-4",
                     hostfile=True)
    assert max_abs_diff(work, "runs/student-1", "runs/student-4") <= 1e-5
    assert world_lines(work / "logs" / "student-4") == {r: (h, local, PER_HOST) for r, h, local in LAYOUT}


# --- monitoring across hosts --------------------------------------------------------------------

class PrometheusOnHost(Prometheus):
    """The test's Prometheus client, asking from inside the host that runs the server."""

    def __init__(self, hosts, host, port):
        super().__init__(port)
        self.hosts, self.host = hosts, host

    def api(self, path, **params):
        body = json.loads(self.hosts.http_get(self.host, f"{self.url}/api/v1/{path}?{urllib.parse.urlencode(params)}"))
        assert body["status"] == "success", body
        return body["data"]


def test_prometheus_on_the_head_scrapes_every_hosts_exporters(hosts, work, tmp_path):
    need_tools("prometheus")
    job_name = f"chimera-multinode-{os.getpid()}"
    sd_dir = tmp_path / "sd"
    sd_dir.mkdir()
    sd_file = sd_dir / "chimera.json"
    config = prometheus_config(tmp_path, sd_dir)
    job = prom_proc = None
    try:
        job = popen_across_hosts(hosts, work, "train-teacher", "train.steps=100000", "train.max_minutes=2",
                                 "train.log_every=100", "train.out=runs/scraped", "monitoring.enabled=true",
                                 "monitoring.bind=0.0.0.0", f"monitoring.port={METRICS_PORT}",
                                 f"monitoring.sd_file={sd_file}", f"monitoring.job={job_name}", log="logs/scraped")
        prom_proc = hosts.popen(HEAD, ["prometheus", f"--config.file={config}",
                                       f"--storage.tsdb.path={tmp_path / 'data'}",
                                       "--web.listen-address=127.0.0.1:9090", "--log.level=warn"],
                                stdout=open(tmp_path / "prometheus.log", "w"), stderr=subprocess.STDOUT,
                                start_new_session=True)
        prom = PrometheusOnHost(hosts, HEAD, 9090)
        wait_for(lambda: sd_file.exists(), timeout=120, what=f"rank 0's file-SD {sd_file}")
        targets = {t for group in json.loads(sd_file.read_text()) for t in group["targets"]}
        assert targets == exporters(), targets

        up_query = f'up{{job="{job_name}"}}'

        def all_up():
            try:
                up = prom.query(up_query)
            except (OSError, AssertionError, ValueError):
                return False  # not ready yet
            return {r["metric"]["instance"]: r["value"][1] for r in up} == {t: "1" for t in exporters()}
        deadline = time.time() + 90
        while not all_up():
            assert job.poll() is None, job.stdout.read()[-3000:]
            assert prom_proc.poll() is None, (tmp_path / "prometheus.log").read_text()[-3000:]
            assert time.time() < deadline, f"not every exporter up: {prom.query(up_query)}"
            time.sleep(1)
        # Each target is the rank its host and port say (the labels the exporters give themselves).
        ranks = {r["metric"]["instance"]: (r["metric"].get("host"), r["metric"].get("rank"))
                 for r in prom.query(f'chimera_steps_total{{job="{job_name}"}}')}
        assert ranks == {f"{h}:{METRICS_PORT + local}": (h, str(r)) for r, h, local in LAYOUT}, ranks
        job.send_signal(signal.SIGUSR1)  # to mpirun: the graceful stop, forwarded to every rank
        out, _ = job.communicate(timeout=120)
        assert job.returncode == 75, out[-3000:]
    finally:
        stop(job)
        stop(prom_proc)
        hosts.kill_all(HEAD, program="prometheus")


# --- a lost host --------------------------------------------------------------------------------

LOST_TIMEOUT_S = 10
LOST_COMMON = ["train.steps=24", "train.batch_size=4", "checkpoint.every_steps=4", "checkpoint.keep=2",
               "train.bf16=false", f"distributed.timeout_s={LOST_TIMEOUT_S}"]


@pytest.fixture(scope="module")
def uninterrupted(hosts, work):
    run_across_hosts(hosts, work, "train-teacher", *LOST_COMMON, "train.out=runs/lost-full", log="logs/lost-full")
    return "runs/lost-full"


@pytest.mark.parametrize("how", ["ranks-killed", "link-down"])
def test_a_lost_host_ends_the_job_naming_it_and_a_rerun_resumes_exactly(hosts, work, uninterrupted, how):
    lost, lost_ranks = HOSTS[1], [r for r, h, _ in LAYOUT if h == HOSTS[1]]
    out = f"runs/lost-{how}"
    if how == "link-down":
        # After the ranks abort, mpirun tells nodeb's daemon to stop: a message to a host gone
        # mid-send is retried for the kernel's tcp_retries2 (15: ~15 min) before mpirun gives up.
        # This test's network gives up after ~10 s (CLUSTER.md: "A lost host").
        hosts.sysctl(HEAD, "net.ipv4.tcp_retries2", 4)
    job = popen_across_hosts(hosts, work, "train-teacher", *LOST_COMMON, "train.log_every=1", f"train.out={out}",
                             log=f"logs/lost-{how}")
    try:
        seen = wait_for_line(job, r"step (9|1[0-5])/24")  # past two checkpoints, well before the end
        assert hosts.pids_of(lost, CHIMERA_BIN), "no ranks running on " + lost
        cut = time.time()
        if how == "ranks-killed":
            hosts.kill_all(lost, program=CHIMERA_BIN)
        else:
            hosts.set_link(lost, up=False)
        # The ranks on the surviving host end by themselves (the watchdog, or a broken connection).
        survivors_gone = None
        while time.time() < cut + 60:
            if not hosts.pids_of(HEAD, CHIMERA_BIN):
                survivors_gone = time.time() - cut
                break
            time.sleep(0.1)
        rest, _ = job.communicate(timeout=90)
        ended = time.time() - cut
    finally:
        stop(job)
        hosts.set_link(lost, up=True)
        hosts.kill_all(lost, program="orted")  # cut off from mpirun, nodeb's daemon waits forever
        hosts.kill_all(lost, program=CHIMERA_BIN)
    output = "".join(seen) + rest
    assert job.returncode not in (0, 75), output[-3000:]
    # At most timeout_s, then 2 s of peer queries and 3 s of MPI_Abort (collective_watchdog.cpp);
    # 3 s more for a loaded machine.
    assert survivors_gone is not None and survivors_gone < LOST_TIMEOUT_S + 8, (survivors_gone, output[-3000:])
    if how == "ranks-killed":
        # The ranks' connections break at once; mpirun reports which rank died where.
        assert survivors_gone < LOST_TIMEOUT_S, survivors_gone
        assert re.search(rf"rank ({'|'.join(map(str, lost_ranks))}) with PID \d+ on node {lost} exited on signal 9",
                         output), output[-3000:]
    else:
        # Nothing breaks, the all-reduce waits: the watchdog names who is missing and where.
        late = "; ".join(f"{r} (did not answer: dead or frozen; host {lost})" for r in lost_ranks)
        assert f"late rank(s): {late}" in output, output[-3000:]
        ranks = ", ".join(map(str, lost_ranks))
        assert f"lost host(s): {lost} (ranks {ranks} did not answer)" in output, output[-3000:]
        assert ended < LOST_TIMEOUT_S + 40, ended
    resumed = run_across_hosts(hosts, work, "train-teacher", *LOST_COMMON, f"train.out={out}",
                               "checkpoint.resume=auto", log=f"logs/lost-{how}-resumed")
    assert "resumed from" in resumed.stdout, resumed.stdout[-2000:]
    assert max_abs_diff(work, uninterrupted, out) <= 1e-6


# --- SLURM with two nodes -----------------------------------------------------------------------

class TwoNodeCluster(Cluster):
    """test_slurm_jobs' Cluster, its client commands (sbatch, scontrol, ...) run on the head."""

    def __init__(self, root, hosts):
        super().__init__(root)
        self.hosts = hosts
        self.env.update(hosts.env)

    def run(self, *cmd, **kw):
        return super().run(*self.hosts.argv(HEAD, [str(c) for c in cmd]), **kw)


@pytest.fixture(scope="module")
def cluster(hosts, tmp_path_factory):
    need_tools("slurmctld", "slurmd", "munged", "sbatch", "scontrol", "squeue", "sinfo", "srun")
    root = tmp_path_factory.mktemp("slurm2")
    env = {**os.environ, **hosts.env, "CHIMERA_SLURM_ENTER": str(ENTER_HOST),
           "CHIMERA_SLURM_NODES": " ".join(f"{h}={hosts.addr[h]}" for h in HOSTS)}
    try:
        up = subprocess.run([str(CLUSTER), "up", str(root)], capture_output=True, text=True, env=env, timeout=90)
        assert up.returncode == 0, f"two-node SLURM did not come up:\n{up.stdout}\n{up.stderr}"
        yield TwoNodeCluster(root, hosts)
    finally:
        subprocess.run([str(CLUSTER), "down", str(root)], capture_output=True, env=env, timeout=60)
        for h in HOSTS:  # whatever a failed job left (slurmstepd, ranks)
            hosts.kill_all(h)


@pytest.fixture
def slurm_work(work, tmp_path):
    """A submit directory with logs/ and the tiny data set (configs/tiny.yaml: datasets/...)."""
    (tmp_path / "logs").mkdir()
    (tmp_path / "datasets").symlink_to(work / "datasets", target_is_directory=True)
    return tmp_path


TWO_NODES = ["--nodes=2", f"--ntasks={len(LAYOUT)}", f"--ntasks-per-node={PER_HOST}"]


def check_two_node_ranks(work, job, name="chimera-teacher", restart=0):
    log = batch_log(work, job)
    assert f"nodes 2 [{','.join(HOSTS)}], tasks {len(LAYOUT)} (per node {PER_HOST}(x2))" in log, log
    for r, h, local in LAYOUT:
        text = rank_log(work, job, r, name)
        assert f"launcher=srun host={h} rank={r}/{len(LAYOUT)} local_rank={local}/{PER_HOST}" in text, text
        assert f"restart={restart}" in text, text


def test_sbatch_on_two_nodes_equals_one_rank(cluster, slurm_work, work):
    common = ["train.steps=3", "train.batch_size=4", *EQUIVALENCE]
    one_rank(work, "train-teacher", *common, "train.out=runs/slurm-teacher-1")
    out = slurm_work / "teacher"
    job = submit(cluster, slurm_work, "train-teacher.sbatch", *common, f"train.out={out}", sbatch=TWO_NODES)
    rec = cluster.wait(job, timeout=120)
    assert rec["JobState"] == "COMPLETED", f"{rec}\n{batch_log(slurm_work, job)}"
    check_two_node_ranks(slurm_work, job)
    assert max_abs_diff(work, work / "runs/slurm-teacher-1", out) <= 1e-5


def test_preemption_on_two_nodes_requeues_and_resumes_on_both(cluster, slurm_work):
    out = slurm_work / "teacher"
    steps = 100
    job = submit(cluster, slurm_work, "train-teacher.sbatch", f"train.out={out}", f"train.steps={steps}",
                 sbatch=TWO_NODES, env={"CHIMERA_SIGNAL_DELAY_S": "0"})
    wait_for(lambda: has_checkpoint(out), timeout=120, what="a first checkpoint")
    cluster.run("scancel", "--signal=USR1", "--batch", job)
    rec = cluster.wait(job, timeout=150)
    check_preempted_and_resumed(slurm_work, job, out, steps, rec)
    # Every rank, on both nodes, was stopped by the signal and started again where SLURM put it.
    check_two_node_ranks(slurm_work, job, restart=1)
    for r, _, _ in LAYOUT:
        assert "SIGUSR1: stop requested" in rank_log(slurm_work, job, r), r


def test_pipeline_chains_its_jobs_on_two_nodes(cluster, slurm_work):
    run = slurm_work / "pipe"
    sbatch = " ".join(["--gpus-per-node=0", "--cpus-per-task=1", *TWO_NODES, "--time=5",
                       f"--output={slurm_work}/logs/%x-%j.out"])
    p = cluster.run(SLURM_DIR / "pipeline.sh", "--config", TINY, "--run-dir", run, "--sbatch", sbatch,
                    "--", "train.steps=3", cwd=slurm_work,
                    env={**cluster.env, "CHIMERA_BIN": CHIMERA_BIN, "CHIMERA_TIME_MARGIN_S": "60"})
    ids = dict(kv.split("=") for kv in p.stdout.split())
    assert cluster.job(ids["cache"])["Dependency"].startswith(f"afterok:{ids['teacher']}")
    assert cluster.job(ids["student"])["Dependency"].startswith(f"afterok:{ids['cache']}")
    names = {"teacher": "chimera-teacher", "cache": "chimera-cache", "student": "chimera-student"}
    for stage in ("teacher", "cache", "student"):
        rec = cluster.wait(ids[stage], timeout=150)
        assert rec["JobState"] == "COMPLETED", f"{stage}: {rec}\n{batch_log(slurm_work, ids[stage])}"
        check_two_node_ranks(slurm_work, ids[stage], name=names[stage])
    assert checkpoint_step(run / "teacher") == 3 and checkpoint_step(run / "student") == 3
    assert any((run / "cache").iterdir())
