"""launch/mpirun.sh with a real OpenMPI `mpirun -np 2` on this machine (CPU, oversubscribed).

The preemption tests run tests/slurm/fake_chimera.sh (the stand-in with Chimera's command line
and checkpoint/exit-75 behaviour); `chimera config print` and, once they exist, the real tiny
teacher and distill stages run the real binary (those tests skip while a stage still says
"not implemented yet").
"""
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest

from conftest import CHIMERA_BIN, SOURCE_DIR

MPIRUN_SH = SOURCE_DIR / "launch" / "mpirun.sh"
STANDIN = SOURCE_DIR / "tests" / "slurm" / "fake_chimera.sh"
TINY = SOURCE_DIR / "configs" / "tiny.yaml"
REQUEUE_CODE = 75

pytestmark = pytest.mark.skipif(shutil.which("mpirun") is None, reason="needs OpenMPI's mpirun")


def mpi_env(tmp_path, **extra):
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_btl="self,vader,tcp", OMPI_MCA_btl_vader_single_copy_mechanism="none",
               CHIMERA_LOG_DIR=str(tmp_path / "logs"), CHIMERA_FAKE_STEP_S="0.1")
    env.pop("CUDA_VISIBLE_DEVICES", None)
    env.update(extra)
    return env


def launch(tmp_path, *args, bin=CHIMERA_BIN, np=2, timeout=300, **env):
    return subprocess.run([str(MPIRUN_SH), "-n", str(np), "--ppn", str(np), "--oversubscribe", "--",
                           *map(str, args)], capture_output=True, text=True, timeout=timeout,
                          cwd=tmp_path, env=mpi_env(tmp_path, CHIMERA_BIN=str(bin), **env))


def events(out_dir):
    return [dict(w.partition("=")[::2] for w in line.split())
            for line in (out_dir / "events.log").read_text().splitlines()]


def test_two_ranks_run_a_stage_end_to_end(tmp_path):
    for stage, key in (("train-teacher", "train.out"), ("distill", "distill.out")):
        out = tmp_path / stage
        p = launch(tmp_path, stage, "--config", TINY, f"{key}={out}", "train.steps=8", bin=STANDIN)
        assert p.returncode == 0, p.stdout + p.stderr
        ev = events(out)
        assert {e["rank"] for e in ev if "done" in e} == {"0", "1"}
        assert all(e["world"] == "2" for e in ev if "start" in e)
        assert (out / "latest").read_text().strip() == "step-000008"
    # The world line (per rank, in the rank's own log).
    for r in (0, 1):
        text = (tmp_path / "logs" / f"rank-{r}.log").read_text()
        assert f"launcher=mpirun host=" in text and f"rank={r}/2 local_rank={r}/2" in text


def test_usr1_checkpoints_exits_75_and_resumes(tmp_path):
    out = tmp_path / "teacher"
    args = [str(MPIRUN_SH), "-n", "2", "--ppn", "2", "--oversubscribe", "--", "train-teacher",
            "--config", str(TINY), f"train.out={out}", "train.steps=60"]
    env = mpi_env(tmp_path, CHIMERA_BIN=str(STANDIN))
    proc = subprocess.Popen(args, cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    # Signal only once both ranks have their USR1 trap (they log "start" right after setting
    # it) and a checkpoint exists: under load one rank can start seconds after the other, and
    # a USR1 before its trap would kill it.
    def both_started():
        log = out / "events.log"
        started = {e["rank"] for e in events(out) if "start" in e} if log.exists() else set()
        return started == {"0", "1"} and (out / "latest").exists()
    deadline = time.time() + 60
    while not both_started() and time.time() < deadline:
        time.sleep(0.1)
    # mpirun.sh exec's mpirun, which forwards SIGUSR1 to every rank.
    proc.send_signal(signal.SIGUSR1)
    output, _ = proc.communicate(timeout=60)
    assert proc.returncode == REQUEUE_CODE, output
    ev = events(out)
    stopped = {e["step"] for e in ev if e.get("reason") == "signal"}
    assert len(stopped) == 1 and {e["rank"] for e in ev if e.get("reason") == "signal"} == {"0", "1"}
    (step,) = stopped
    assert 0 < int(step) < 60
    p = launch(tmp_path, "train-teacher", "--config", TINY, f"train.out={out}", "train.steps=60",
               "checkpoint.resume=auto", bin=STANDIN)
    assert p.returncode == 0, p.stdout + p.stderr
    resumed = [e for e in events(out) if "start" in e and e["resume"] == "auto"]
    assert {e["step"] for e in resumed} == {step}


def test_config_print_with_the_real_binary(tmp_path):
    p = launch(tmp_path, "config", "print", "--config", TINY)
    assert p.returncode == 0, p.stdout + p.stderr
    # Both ranks ran the real binary: each rank's log has the resolved config.
    for r in (0, 1):
        text = (tmp_path / "logs" / f"rank-{r}.log").read_text()
        assert f"rank={r}/2" in text and "max_minutes:" in text, text


def test_two_ranks_on_one_gpu_are_refused(tmp_path):
    p = launch(tmp_path, "config", "print", "--config", TINY, CUDA_VISIBLE_DEVICES="0")
    assert p.returncode == 2, p.stdout + p.stderr
    assert "two ranks would share a GPU" in p.stdout + p.stderr


def test_real_tiny_teacher_and_distill(tmp_path):
    """The tiny pipeline under `mpirun -np 2`; skips at the first stage not implemented yet."""
    def stage(*args, np=2):
        p = launch(tmp_path, *args, "--config", TINY, np=np, timeout=600)
        if "not implemented yet" in p.stdout + p.stderr:
            pytest.skip(f"chimera {args[0]} is not implemented yet")
        assert p.returncode == 0, f"chimera {' '.join(map(str, args))}:\n{p.stdout}\n{p.stderr}"
        return p

    stage("simulate", np=1)
    teacher = tmp_path / "runs" / "teacher"
    stage("train-teacher", f"train.out={teacher}", "train.steps=4")
    assert (teacher / "checkpoints" / "latest").exists()
    # The teacher-target cache (build-cache) has not landed: distil from the live teacher.
    student = tmp_path / "runs" / "student"
    stage("distill", "distill.teacher=live", f"distill.teacher_checkpoint={teacher}", f"distill.out={student}",
          "train.steps=4")
    assert (student / "checkpoints" / "latest").exists()


def test_dry_run_builds_the_multi_host_command(tmp_path):
    hostfile = tmp_path / "hosts"
    hostfile.write_text("# two nodes, 4 GPUs each\nnode1 slots=4\nnode2 slots=4\n")
    env = mpi_env(tmp_path, CHIMERA_BIN=str(STANDIN), NCCL_SOCKET_IFNAME="ib0", NCCL_IB_HCA="mlx5_0")
    p = subprocess.run([str(MPIRUN_SH), "--hostfile", str(hostfile), "--ppn", "4", "--dry-run", "--",
                        "train-teacher", "--config", "c.yaml"], capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stderr
    cmd = p.stdout
    assert "-np 8 --map-by ppr:4:node --bind-to socket" in cmd
    assert f"--hostfile {hostfile}" in cmd
    for var in ("NCCL_SOCKET_IFNAME", "NCCL_IB_HCA", "NCCL_NVLS_ENABLE", "CHIMERA_EXPECT_WORLD_SIZE"):
        assert f"-x {var}" in cmd
    assert cmd.rstrip().endswith(f"launch/rank.sh {STANDIN} train-teacher --config c.yaml")
