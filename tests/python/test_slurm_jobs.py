"""The sbatch scripts in launch/slurm/ against a real one-node SLURM (slurmctld + slurmd on
loopback, brought up by tests/slurm/cluster.sh in a temporary directory, torn down at the end),
running the real `chimera` stages on the tiny config with 2 tasks.

They run by default wherever Debian's slurmctld, slurmd, slurm-client and munge are installed
(scripts/setup.sh) and the tests run as root (SlurmUser=root), and skip with the reason otherwise.
CHIMERA_SLURM_PAYLOAD=standin runs tests/slurm/fake_chimera.sh (the stand-in with Chimera's command
line and preemption behaviour) instead; the pipeline test falls back to it by itself while
`chimera build-cache` says "not implemented yet".

Timing notes (what made the first version flaky under load):
- jobs get --time=5: the templates' `--signal=B:USR1@120` fires as soon as a job has less than
  120 s left, so a --time=2 job got a preemption signal a few seconds in (at slurmctld's next
  periodic check), checkpointed, requeued and restarted in tests that never asked for it;
- preemption is signalled only after the first checkpoint exists, so the run is past start-up
  (the scripts cope with an earlier signal too: launch/signals.h, launch/slurm/common.sh).
"""
import json
import os
import re
import shutil
import socket
import subprocess
import time
from pathlib import Path

import pytest
import yaml

from conftest import CHIMERA_BIN, SOURCE_DIR

PAYLOAD = os.environ.get("CHIMERA_SLURM_PAYLOAD", "chimera")  # "chimera" | "standin"

STANDIN = SOURCE_DIR / "tests" / "slurm" / "fake_chimera.sh"
CLUSTER = SOURCE_DIR / "tests" / "slurm" / "cluster.sh"
SLURM_DIR = SOURCE_DIR / "launch" / "slurm"
TINY = SOURCE_DIR / "configs" / "tiny.yaml"
REQUEUE_CODE = 75


def _missing():
    need = ["slurmctld", "slurmd", "munged", "sbatch", "scontrol", "squeue", "sinfo", "srun"]
    missing = [b for b in need if shutil.which(b) is None]
    if missing:
        return f"needs Debian's slurmctld/slurmd/slurm-client/munge (scripts/setup.sh); missing: {' '.join(missing)}"
    if os.geteuid() != 0:
        return "needs root (the throw-away cluster runs with SlurmUser=root)"
    if PAYLOAD == "chimera" and not os.access(CHIMERA_BIN, os.X_OK):
        return f"chimera binary {CHIMERA_BIN} not built"
    return ""


pytestmark = pytest.mark.skipif(bool(_missing()), reason=_missing() or "-")


def payload_bin():
    return CHIMERA_BIN if PAYLOAD == "chimera" else str(STANDIN)


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Cluster:
    def __init__(self, root: Path):
        self.root = root
        self.env = dict(os.environ, SLURM_CONF=str(root / "slurm.conf"), CHIMERA_HOME=str(SOURCE_DIR))

    def run(self, *cmd, check=True, timeout=60, env=None, cwd=None):
        p = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=timeout,
                           env=env or self.env, cwd=cwd)
        if check and p.returncode != 0:
            raise AssertionError(f"{cmd} exited {p.returncode}\nstdout:\n{p.stdout}\nstderr:\n{p.stderr}"
                                 f"\n{self.daemon_logs()}")
        return p

    def daemon_logs(self):
        return subprocess.run([str(CLUSTER), "logs", str(self.root)], capture_output=True,
                              text=True).stdout

    def job(self, job_id):
        """`scontrol show job -o` as a dict (no slurmdbd here: sacct is not available)."""
        out = self.run("scontrol", "show", "job", "-o", job_id).stdout
        return dict(re.findall(r"(\w+)=(\S*)", out))

    @staticmethod
    def progress(rec):
        """What moves while a job makes progress: its state and restarts, and the bytes its batch log
        and its ranks' logs (logs/<name>-<id>/) have written."""
        out = Path(rec.get("StdOut", "")) if rec.get("StdOut") else None
        written = 0
        if out is not None:
            if out.is_file():
                written += out.stat().st_size
            ranks = out.parent / f"{rec.get('JobName', '')}-{rec.get('JobId', '')}"
            if ranks.is_dir():
                written += sum(f.stat().st_size for f in ranks.iterdir() if f.is_file())
        return rec.get("JobState"), rec.get("Restarts"), written

    def wait(self, job_id, states=("COMPLETED",), timeout=60, release_requeued=True):
        """Polls until the job reaches one of `states` (or a final state), returns its record.

        `timeout` is how long the job may go without progress (Cluster.progress: a state change,
        a restart, a line in its logs), not a fixed clock: a loaded machine runs the same job
        slower, and a stuck job still fails after `timeout`. At most 6 x timeout in all.

        A requeued job waits ~2 minutes for its BeginTime (SLURM's cool-down after
        `scontrol requeue`); the test releases it early with `scontrol update StartTime=now+5`,
        what an admin would do, so the test stays short. Not at once: slurmd refuses to start a
        job id again while the previous run's credential is still revoked ("Job credential
        revoked", seen with a release 0.5 s after the requeue). The job script is not involved."""
        final = {"COMPLETED", "FAILED", "CANCELLED", "TIMEOUT", "NODE_FAIL", "OUT_OF_MEMORY",
                 "BOOT_FAIL", "DEADLINE", "PREEMPTED"}
        deadline, cap = time.time() + timeout, time.time() + 6 * timeout
        rec, seen = {}, None
        released = False
        while time.time() < min(deadline, cap):
            rec = self.job(job_id)
            state = rec.get("JobState")
            if self.progress(rec) != seen:
                seen, deadline = self.progress(rec), time.time() + timeout
            if state in states or state in final:
                return rec
            if release_requeued and not released and state == "PENDING" \
                    and rec.get("Reason") == "BeginTime" and int(rec.get("Restarts", "0")) > 0:
                self.run("scontrol", "update", f"JobId={job_id}", "StartTime=now+5", check=False)
                released = True
            time.sleep(0.5)
        raise AssertionError(f"job {job_id} still {rec.get('JobState')}, no progress for {timeout} s (or over "
                             f"{6 * timeout} s in all): {rec}\n{self.daemon_logs()}")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    root = tmp_path_factory.mktemp("slurm")
    env = dict(os.environ, CHIMERA_SLURMCTLD_PORT=str(free_port()), CHIMERA_SLURMD_PORT=str(free_port()))
    up = subprocess.run([str(CLUSTER), "up", str(root)], capture_output=True, text=True, env=env,
                        timeout=90)
    assert up.returncode == 0, f"SLURM did not come up:\n{up.stdout}\n{up.stderr}"
    try:
        yield Cluster(root)
    finally:
        subprocess.run([str(CLUSTER), "down", str(root)], capture_output=True, timeout=60)


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    """The tiny data set, simulated once for the module (configs/tiny.yaml: datasets/tiny/*.h5)."""
    root = tmp_path_factory.mktemp("tiny-data")
    if PAYLOAD == "chimera":
        p = subprocess.run([CHIMERA_BIN, "simulate", "--config", str(TINY)], cwd=root,
                           capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, p.stdout + p.stderr
    return root / "datasets"


@pytest.fixture
def work(tmp_path, cluster, tiny_data):
    """A submit directory with logs/ (sbatch does not create the --output directory) and the tiny
    data set where the config looks for it (relative to the job's working directory)."""
    (tmp_path / "logs").mkdir()
    if PAYLOAD == "chimera":
        (tmp_path / "datasets").symlink_to(tiny_data, target_is_directory=True)
    return tmp_path


# sbatch options that fit the test node: 1 node, 2 tasks, no GPU, 1 CPU per task. They override
# the templates' #SBATCH defaults (8 tasks and 8 GPUs per node) the way a user would.
TEST_SBATCH = ["--nodes=1", "--ntasks=2", "--ntasks-per-node=2", "--gpus-per-node=0",
               "--cpus-per-task=1"]
# Minutes. More than the 2 minutes of the templates' --signal=B:USR1@120 lead (see the docstring).
TIME_LIMIT = "5"


def job_env(cluster, payload=None, **extra):
    return {**cluster.env, "CHIMERA_BIN": payload or payload_bin(), "CHIMERA_TIME_MARGIN_S": "60",
            "CHIMERA_FAKE_STEP_S": "0.2", **extra}


def submit(cluster, work, script, *args, sbatch=(), env=None, time_limit=TIME_LIMIT):
    cmd = ["sbatch", "--parsable", *TEST_SBATCH, f"--time={time_limit}", f"--chdir={work}",
           f"--output={work}/logs/%x-%j.out", *sbatch, str(SLURM_DIR / script),
           "--config", str(TINY), *args]
    out = cluster.run(*cmd, env=job_env(cluster, **(env or {}))).stdout.strip()
    return out.split(";")[0]


def batch_log(work, job_id):
    (log,) = (work / "logs").glob(f"*-{job_id}.out")
    return log.read_text()


def rank_log(work, job_id, rank, name="chimera-teacher"):
    return (work / "logs" / f"{name}-{job_id}" / f"rank-{rank}.log").read_text()


def events(out_dir):
    """The stand-in's event log as a list of dicts: key=value words, bare words map to ""."""
    return [dict(w.partition("=")[::2] for w in line.split())
            for line in (out_dir / "events.log").read_text().splitlines()]


def has_checkpoint(out_dir):
    return (out_dir / ("checkpoints/latest" if PAYLOAD == "chimera" else "latest")).exists()


def checkpoint_info(out_dir):
    """The latest checkpoint's manifest (`chimera checkpoint info RUN --json`)."""
    info = subprocess.run([CHIMERA_BIN, "checkpoint", "info", str(out_dir), "--json"],
                          capture_output=True, text=True)
    assert info.returncode == 0, f"no valid checkpoint in {out_dir}: {info.stdout}{info.stderr}"
    return json.loads(info.stdout)


def checkpoint_step(out_dir, payload=None):
    if (payload or PAYLOAD) == "chimera":
        return checkpoint_info(out_dir)["step"]
    latest = out_dir / "latest"
    assert latest.exists(), f"no checkpoint pointer {latest}"
    return int((out_dir / latest.read_text().strip() / "state").read_text())


def wait_for(predicate, timeout=60, what="condition"):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if predicate():
            return
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


def test_cluster_runs_a_two_task_step(cluster):
    info = cluster.run("sinfo", "-h", "-N", "-o", "%N %t %c").stdout.split()
    assert info[0] == "localhost" and info[1] == "idle" and int(info[2]) >= 2
    p = cluster.run("srun", "--ntasks=2", "bash", "-c", "echo $SLURM_PROCID/$SLURM_NTASKS")
    assert sorted(p.stdout.split()) == ["0/2", "1/2"]


@pytest.mark.parametrize("script", ["train-teacher.sbatch", "build-cache.sbatch", "distill.sbatch"])
def test_templates_pass_sbatch_test_only(cluster, script):
    # With their own #SBATCH defaults (8 GPUs) the templates do not fit the test node, which
    # sbatch --test-only must say; with the test node's sizes they validate.
    p = cluster.run("sbatch", "--test-only", *TEST_SBATCH, "--time=5", str(SLURM_DIR / script),
                    check=False)
    assert p.returncode == 0, p.stderr
    assert "to start at" in p.stderr
    bad = cluster.run("sbatch", "--test-only", str(SLURM_DIR / script), check=False)
    assert bad.returncode != 0


def test_two_task_job_completes_with_checkpoint(cluster, work):
    out = work / "run-teacher"
    job = submit(cluster, work, "train-teacher.sbatch", f"train.out={out}", "train.steps=10")
    rec = cluster.wait(job, timeout=120)
    log = batch_log(work, job)
    assert rec["JobState"] == "COMPLETED", f"{rec}\n{log}"
    assert rec["ExitCode"] == "0:0" and rec["Restarts"] == "0", f"{rec}\n{log}"
    assert checkpoint_step(out) == 10
    # The allocation and the resolved world are printed at start, per job and per rank.
    assert "tasks 2 (per node 2)" in log and "nodes 1 [localhost]" in log
    # The --time budget (5 min, minus the 60 s margin) reached Chimera as train.max_minutes.
    minutes = float(re.search(r"train\.max_minutes=([\d.]+)", log).group(1))
    assert 3.0 <= minutes <= 4.0, log
    # sbatch's --cpus-per-task reaches the step (srun does not inherit it), and each task's
    # intra-op threads fit its one core.
    assert re.search(r"chimera sbatch: srun .*--cpus-per-task=1", log), log
    for r in (0, 1):
        text = rank_log(work, job, r)
        assert f"launcher=srun host=" in text and f"rank={r}/2 local_rank={r}/2" in text, text
        assert "omp_threads=1" in text, text
    if PAYLOAD == "chimera":
        assert checkpoint_info(out)["world_size"] == 2
        assert f"config: the resolved settings are in {out}/config.yaml" in rank_log(work, job, 0)
        assert f"max_minutes: {minutes:g}" in (out / "config.yaml").read_text()
        assert "[teacher] finished 10 steps" in rank_log(work, job, 0)
    else:
        ev = events(out)
        assert {e["rank"] for e in ev if "done" in e} == {"0", "1"}
        assert all(e["world"] == "2" for e in ev if "start" in e)
        assert {e["max_minutes"] for e in ev if "start" in e} == {f"{minutes:.2f}"}


def check_preempted_and_resumed(work, job, out, steps, rec, name="chimera-teacher"):
    """Checkpointed on the signal (exit 75), requeued once, resumed from that checkpoint, finished."""
    log = batch_log(work, job)
    assert rec["JobState"] == "COMPLETED" and rec["ExitCode"] == "0:0", f"{rec}\n{log}"
    assert int(rec["Restarts"]) == 1, f"{rec}\n{log}"
    assert f"step exited {REQUEUE_CODE}" in log and "requeueing job" in log, log
    assert "restart 1" in log and "step exited 0" in log, log
    assert checkpoint_step(out) == steps
    if PAYLOAD == "chimera":
        rank0 = rank_log(work, job, 0, name)
        first, sep, second = rank0.partition("stopped with a checkpoint")
        assert sep, rank0
        # The step the first run stopped at is the last one it logged (log_every: 1)...
        stopped_at = int(re.findall(r"\] step (\d+)/%d " % steps, first)[-1])
        assert 0 < stopped_at < steps, rank0
        # ... and the requeued run started from exactly that checkpoint.
        resumed = re.search(r"\] resumed from (\S+) at step (\d+)", second)
        assert resumed, rank0
        assert int(resumed.group(2)) == stopped_at
        assert resumed.group(1).endswith(f"step-{stopped_at:06d}"), resumed.group(0)
        assert re.search(r"\] step %d/%d " % (stopped_at + 1, steps), second), second
        assert f"finished {steps} steps" in second, second
        for r in (0, 1):  # every rank got the signal, none died of it
            text = rank_log(work, job, r, name)
            assert "SIGUSR1: stop requested" in text, text
            assert "restart=1" in text, text
    else:
        ev = events(out)
        signal_ckpt = [e for e in ev if e.get("reason") == "signal"]
        assert {e["rank"] for e in signal_ckpt} == {"0", "1"}, ev
        stopped_at = int(signal_ckpt[0]["step"])
        assert 0 < stopped_at < steps
        assert {e["step"] for e in ev if e.get("exit") == str(REQUEUE_CODE)} == {str(stopped_at)}
        restarts = [e for e in ev if "start" in e and e["restart"] == "1"]
        assert {e["rank"] for e in restarts} == {"0", "1"}
        assert all(e["step"] == str(stopped_at) and e["resume"] == "auto" for e in restarts), restarts
        assert {e["rank"] for e in ev if "done" in e} == {"0", "1"}
    return stopped_at


# Long enough to be signalled mid-run after the first checkpoint (step 5), short enough to finish.
PREEMPT_STEPS = 100  # long enough to still run when the signal comes, on an idle machine too
# The tests signal only after the first checkpoint, when srun/mpirun and the ranks have long
# installed their handlers: the batch shell may forward at once (the default 3 s grace is for
# a signal during start-up, and would let a fast tiny job finish before it is forwarded).
PREEMPT_ENV = {"CHIMERA_SIGNAL_DELAY_S": "0"}


@pytest.mark.parametrize("how", ["--batch", "--full"])
def test_preemption_checkpoints_requeues_and_resumes(cluster, work, how):
    out = work / "run-teacher"
    job = submit(cluster, work, "train-teacher.sbatch", f"train.out={out}",
                 f"train.steps={PREEMPT_STEPS}", env=PREEMPT_ENV)
    wait_for(lambda: has_checkpoint(out), what="a first checkpoint")
    # What SLURM does 120 s before --time (--signal=B:USR1@120), or a preempting admin: --batch
    # signals the batch shell only (it forwards to the step); --full also srun and each task
    # directly (so every rank gets it two or three times).
    cluster.run("scancel", "--signal=USR1", how, job)
    rec = cluster.wait(job, timeout=150)
    check_preempted_and_resumed(work, job, out, PREEMPT_STEPS, rec)


def test_mpirun_inside_the_allocation_preempted_and_requeued(cluster, work):
    # The same with `mpirun` as the launcher (it reads hosts and slots from SLURM), through a
    # requeue: the restarted job runs mpirun again in the new allocation.
    out = work / "run-teacher"
    job = submit(cluster, work, "train-teacher.sbatch", f"train.out={out}",
                 f"train.steps={PREEMPT_STEPS}", env={**PREEMPT_ENV, "CHIMERA_LAUNCHER": "mpirun"})
    wait_for(lambda: has_checkpoint(out), what="a first checkpoint")
    cluster.run("scancel", "--signal=USR1", "--batch", job)
    rec = cluster.wait(job, timeout=150)
    check_preempted_and_resumed(work, job, out, PREEMPT_STEPS, rec)
    log = batch_log(work, job)
    assert log.count("launch/mpirun.sh --np 2 --ppn 2") == 2, log
    for r in (0, 1):
        assert rank_log(work, job, r).count("launcher=mpirun host=") == 2


def test_wrong_world_size_is_refused(cluster, work):
    # The step gets 1 task in a 2-task job: the world would not match SLURM_NTASKS.
    out = work / "run-teacher"
    job = submit(cluster, work, "train-teacher.sbatch", f"train.out={out}",
                 env={"CHIMERA_SRUN_ARGS": "--ntasks=1"})
    rec = cluster.wait(job)
    log = batch_log(work, job)
    assert rec["JobState"] == "FAILED" and rec["ExitCode"] == "2:0", f"{rec}\n{log}"
    assert "refusing layout" in log and "world size 1 (srun) != 2" in log, log
    assert not (out / "checkpoints").exists() and not (out / "latest").exists()


def build_cache_implemented(work):
    if PAYLOAD != "chimera":
        return False
    p = subprocess.run([CHIMERA_BIN, "build-cache", "--config", str(TINY),
                        f"distill.teacher_checkpoint={work}/no-such-teacher", f"cache.out={work}/no-cache"],
                       cwd=work, capture_output=True, text=True, timeout=120)
    return "not implemented yet" not in p.stdout + p.stderr


def test_pipeline_chains_the_three_stages(cluster, work):
    # The real three stages once `chimera build-cache` exists; the stand-in until then.
    payload = "chimera" if build_cache_implemented(work) else "standin"
    run = work / "pipe"
    p = cluster.run(SLURM_DIR / "pipeline.sh", "--config", TINY,
                    "--run-dir", run, "--sbatch", " ".join([*TEST_SBATCH, f"--time={TIME_LIMIT}",
                                                             f"--output={work}/logs/%x-%j.out"]),
                    "--", "train.steps=5",
                    env=job_env(cluster, CHIMERA_BIN if payload == "chimera" else str(STANDIN),
                                CHIMERA_FAKE_STEP_S="0.1"), cwd=work)
    ids = dict(kv.split("=") for kv in p.stdout.split())
    assert cluster.job(ids["cache"])["Dependency"].startswith(f"afterok:{ids['teacher']}")
    assert cluster.job(ids["student"])["Dependency"].startswith(f"afterok:{ids['cache']}")
    for stage in ("teacher", "cache", "student"):
        rec = cluster.wait(ids[stage], timeout=150)
        assert rec["JobState"] == "COMPLETED", f"{stage}: {rec}\n{batch_log(work, ids[stage])}"
    assert checkpoint_step(run / "teacher", payload) == 5
    log = batch_log(work, ids["student"])
    assert f"distill.teacher_checkpoint={run}/teacher" in log
    assert f"distill.cache={run}/cache" in log
    if payload == "chimera":
        assert checkpoint_step(run / "student", payload) == 5
        assert (run / "cache").is_dir() and any((run / "cache").iterdir())
    else:
        def t(stage, what):
            return [float(e["t"]) for e in events(run / stage) if what in e]
        assert max(t("teacher", "done")) < min(t("cache", "start"))
        assert max(t("cache", "done")) < min(t("student", "start"))


def test_plain_scancel_checkpoints_but_does_not_requeue(cluster, work):
    out = work / "run-teacher"
    steps = 400  # cancelled long before the end
    job = submit(cluster, work, "train-teacher.sbatch", f"train.out={out}", f"train.steps={steps}")
    wait_for(lambda: has_checkpoint(out), what="a first checkpoint")
    # SIGTERM to the batch shell, srun and every task; srun forwards its own SIGTERM too, so each
    # rank gets two: the second must not kill it before the checkpoint is written.
    cluster.run("scancel", job)
    wait_for(lambda: "step exited" in batch_log(work, job), what="the step to end")
    rec = cluster.wait(job, states=("CANCELLED",))
    log = batch_log(work, job)
    assert rec["JobState"] == "CANCELLED" and rec["Restarts"] == "0", f"{rec}\n{log}"
    assert f"step exited {REQUEUE_CODE}" in log and "not requeueing" in log, log
    assert 0 < checkpoint_step(out) < steps
    if PAYLOAD == "chimera":
        for r in (0, 1):
            text = rank_log(work, job, r)
            assert "SIGTERM: stop requested" in text and "third time" not in text, text
        assert "stopped with a checkpoint" in rank_log(work, job, 0)


def wait_array(cluster, array_id, tasks, timeout=240):
    """Until every task of job array `array_id` is in a final state; their records by task index."""
    final = {"COMPLETED", "FAILED", "CANCELLED", "TIMEOUT", "NODE_FAIL", "OUT_OF_MEMORY"}
    deadline = time.time() + timeout
    recs = {}
    while time.time() < deadline:
        out = cluster.run("scontrol", "show", "job", "-o", array_id).stdout
        recs = {int(r["ArrayTaskId"]): r for r in (dict(re.findall(r"(\w+)=(\S*)", line))
                                                   for line in out.splitlines() if line.strip())
                if r.get("ArrayTaskId", "").isdigit()}
        if len(recs) == tasks and all(r["JobState"] in final for r in recs.values()):
            return recs
        time.sleep(1)
    raise AssertionError(f"array {array_id}: not all {tasks} tasks ended in {timeout} s: {recs}\n"
                         f"{cluster.daemon_logs()}")


def test_pipeline_dry_run_lays_out_a_lambda_and_seed_sweep(tmp_path):
    """--lambdas x --seeds: one array task per (λ, seed), each its own folder; the Kinaema array per
    seed with distill.weight=0 after the user's keys (it wins over their λ); eval after both arrays."""
    run = tmp_path / "run"
    p = subprocess.run(["bash", str(SLURM_DIR / "pipeline.sh"), "--config", str(TINY), "--run-dir", str(run),
                        "--lambdas", "0.01,0.1", "--seeds", "0,1", "--kinaema", "--eval", "--dry-run", "--",
                        "distill.weight=0.5"], capture_output=True, text=True, cwd=tmp_path, timeout=60)
    assert p.returncode == 0, p.stderr
    students = (run / "arrays" / "student.txt").read_text().splitlines()
    assert students == [f"distill.weight={w} distill.out={run}/chimera-{w}-seed-{s} train.seed={s}"
                        for s in (0, 1) for w in (0.01, 0.1)]
    kinaema = (run / "arrays" / "kinaema.txt").read_text().splitlines()
    assert kinaema == [f"distill.out={run}/kinaema-seed-{s} train.seed={s}" for s in (0, 1)]
    assert "--array=0-3" in p.stderr and "--array=0-1" in p.stderr, p.stderr
    kinaema_line = next(line for line in p.stderr.splitlines() if "kinaema.txt" in line)
    assert kinaema_line.rstrip().endswith("distill.weight=0.5 distill.weight=0"), kinaema_line
    assert "distill.cache" not in kinaema_line and "teacher_checkpoint" not in kinaema_line
    eval_line = next(line for line in p.stderr.splitlines() if "eval.sbatch" in line)
    for folder in ("teacher", "chimera-0.1-seed-1", "kinaema-seed-0"):
        assert f"{run}/{folder}" in eval_line.replace("\\", ""), eval_line
    assert p.stdout.strip() == "teacher=DRYRUN cache=DRYRUN student=DRYRUN kinaema=DRYRUN eval=DRYRUN"


@pytest.mark.skipif(PAYLOAD != "chimera", reason="the sweep's folders and its eval are the real stages'")
def test_pipeline_runs_a_lambda_array_kinaema_and_the_eval_after_them(cluster, work):
    run = work / "sweep"
    sbatch = " ".join([*TEST_SBATCH, f"--time={TIME_LIMIT}", f"--output={work}/logs/%x-%j.out"])
    p = cluster.run(SLURM_DIR / "pipeline.sh", "--config", TINY, "--run-dir", run, "--sbatch", sbatch,
                    "--eval-sbatch", "--ntasks=1 --ntasks-per-node=1", "--lambdas", "0.01,0.1", "--kinaema",
                    # the tiny data set has a train split only
                    "--eval", "--", "train.steps=3", "eval.episodes=2", "eval.split=train",
                    env=job_env(cluster, CHIMERA_BIN), cwd=work)
    ids = dict(kv.split("=") for kv in p.stdout.split())
    dependency = cluster.job(ids["eval"])["Dependency"]
    assert f"afterok:{ids['student']}" in dependency and f"afterok:{ids['kinaema']}" in dependency, dependency
    for stage in ("teacher", "cache"):
        rec = cluster.wait(ids[stage], timeout=150)
        assert rec["JobState"] == "COMPLETED", f"{stage}: {rec}\n{batch_log(work, ids[stage])}"
    students = wait_array(cluster, ids["student"], 2)
    assert all(r["JobState"] == "COMPLETED" for r in students.values()), students
    assert cluster.wait(ids["kinaema"], timeout=150)["JobState"] == "COMPLETED"
    rec = cluster.wait(ids["eval"], timeout=150)
    assert rec["JobState"] == "COMPLETED", f"eval: {rec}\n{batch_log(work, ids['eval'])}"
    # Each task trained its own λ in its own folder; Kinaema at λ = 0.
    for folder, weight in (("chimera-0.01", 0.01), ("chimera-0.1", 0.1), ("kinaema", 0.0)):
        assert checkpoint_step(run / folder) == 3, folder
        assert yaml.safe_load((run / folder / "config.yaml").read_text())["distill"]["weight"] == weight, folder
    results = json.loads((run / "eval" / "results.json").read_text())
    assert len(results["models"]) == 4, [m["name"] for m in results["models"]]  # teacher, 2 students, Kinaema
