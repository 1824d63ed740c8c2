"""The launch scripts without a cluster: shellcheck on every script, and the per-rank wrapper
(launch/rank.sh) and the sbatch helpers (launch/slurm/common.sh) under simulated SLURM / OpenMPI
environments (a stub `squeue` on PATH where they ask SLURM). The real SLURM runs are in
test_slurm_jobs.py, the real mpirun runs in test_launch_mpirun.py."""
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from conftest import SOURCE_DIR

RANK_SH = SOURCE_DIR / "launch" / "rank.sh"
COMMON_SH = SOURCE_DIR / "launch" / "slurm" / "common.sh"
PIPELINE_SH = SOURCE_DIR / "launch" / "slurm" / "pipeline.sh"


def scripts():
    found = []
    for folder in ("launch", "tests/slurm", "scripts"):
        for path in sorted((SOURCE_DIR / folder).rglob("*")):
            if path.suffix in (".sh", ".sbatch"):
                found.append(path)
    return found


def test_every_script_is_found():
    names = {p.name for p in scripts()}
    assert {"mpirun.sh", "rank.sh", "common.sh", "pipeline.sh", "train-teacher.sbatch",
            "build-cache.sbatch", "distill.sbatch", "cluster.sh", "fake_chimera.sh"} <= names


@pytest.mark.skipif(shutil.which("shellcheck") is None, reason="needs shellcheck (scripts/setup.sh)")
def test_shellcheck_passes_on_every_script():
    files = [str(p.relative_to(SOURCE_DIR)) for p in scripts()]
    # -x follows `source`; run from the repo root, where the sbatch scripts' source= paths resolve.
    p = subprocess.run(["shellcheck", "-x", "--shell=bash", *files], cwd=SOURCE_DIR,
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stdout + p.stderr


def clean_env(**vars):
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("SLURM_", "OMPI_", "PMIX_", "CHIMERA_")) and k != "CUDA_VISIBLE_DEVICES"}
    # No nvidia-smi on the PATH: GPUs only as the simulated environment says.
    env["PATH"] = "/usr/bin:/bin"
    env.update({k: str(v) for k, v in vars.items()})
    return env


def rank(tmp_path=None, **vars):
    return subprocess.run([str(RANK_SH), "echo", "payload ran"], capture_output=True, text=True,
                          env=clean_env(**vars))


def test_rank_alone_is_a_single_process():
    p = rank()
    assert p.returncode == 0, p.stderr
    assert "launcher=single" in p.stdout and "rank=0/1 local_rank=0/1 gpus=none" in p.stdout
    assert p.stdout.rstrip().endswith("payload ran")


def test_rank_under_srun_reads_the_step_layout():
    # Rank 3 of 4: two nodes with two tasks each, this is the second task of node 1.
    p = rank(SLURM_JOB_ID=7, SLURM_STEP_ID=0, SLURM_PROCID=3, SLURM_NTASKS=4, SLURM_STEP_NUM_TASKS=4,
             SLURM_LOCALID=1, SLURM_NODEID=1, SLURM_STEP_TASKS_PER_NODE="2(x2)",
             CUDA_VISIBLE_DEVICES="0,1", CHIMERA_EXPECT_WORLD_SIZE=4)
    assert p.returncode == 0, p.stderr
    assert "launcher=srun" in p.stdout and "rank=3/4 local_rank=1/2 gpus=0,1" in p.stdout
    # Uneven layout "3,1": node 1 has one task.
    p = rank(SLURM_STEP_ID=0, SLURM_PROCID=3, SLURM_STEP_NUM_TASKS=4, SLURM_LOCALID=0,
             SLURM_NODEID=1, SLURM_STEP_TASKS_PER_NODE="3,1")
    assert "rank=3/4 local_rank=0/1" in p.stdout, p.stdout + p.stderr


def test_ranks_of_one_host_share_its_cores_for_their_threads():
    """As torchrun: an unset OMP_NUM_THREADS becomes this rank's cores / the ranks on its host
    (all of them when the launcher bound the rank to fewer cores than the host has); a value the
    user set is kept."""
    cpus, host_cpus = len(os.sched_getaffinity(0)), os.cpu_count()
    expected = cpus if cpus < host_cpus else max(1, cpus // 2)
    layout = dict(OMPI_COMM_WORLD_RANK=1, OMPI_COMM_WORLD_SIZE=2, OMPI_COMM_WORLD_LOCAL_RANK=1,
                  OMPI_COMM_WORLD_LOCAL_SIZE=2)
    env = clean_env(**layout)
    env.pop("OMP_NUM_THREADS", None)
    p = subprocess.run([str(RANK_SH), "sh", "-c", "echo threads=$OMP_NUM_THREADS"], capture_output=True,
                       text=True, env=env)
    assert p.returncode == 0, p.stderr
    assert f"threads={expected}" in p.stdout and f"omp_threads={expected}" in p.stdout, p.stdout
    p = subprocess.run([str(RANK_SH), "sh", "-c", "echo threads=$OMP_NUM_THREADS"], capture_output=True,
                       text=True, env=clean_env(OMP_NUM_THREADS=3, **layout))
    assert "threads=3" in p.stdout, p.stdout


def test_ompi_wins_over_slurm_inside_an_allocation():
    p = rank(SLURM_JOB_ID=7, SLURM_NTASKS=2, SLURM_PROCID=0, OMPI_COMM_WORLD_RANK=1,
             OMPI_COMM_WORLD_SIZE=2, OMPI_COMM_WORLD_LOCAL_RANK=1, OMPI_COMM_WORLD_LOCAL_SIZE=2)
    assert p.returncode == 0, p.stderr
    assert "launcher=mpirun" in p.stdout and "rank=1/2 local_rank=1/2" in p.stdout


@pytest.mark.parametrize("vars,message", [
    (dict(OMPI_COMM_WORLD_RANK=0, OMPI_COMM_WORLD_SIZE=2, CHIMERA_EXPECT_WORLD_SIZE=3),
     "world size 2 (mpirun) != 3 tasks"),
    (dict(OMPI_COMM_WORLD_RANK=0, OMPI_COMM_WORLD_SIZE=2, SLURM_JOB_ID=5, SLURM_NTASKS=4),
     "mpirun started 2 ranks but the SLURM allocation has SLURM_NTASKS=4"),
    (dict(OMPI_COMM_WORLD_RANK=0, OMPI_COMM_WORLD_SIZE=2, OMPI_COMM_WORLD_LOCAL_SIZE=2,
          CUDA_VISIBLE_DEVICES="0"), "two ranks would share a GPU"),
    (dict(SLURM_STEP_ID=0, SLURM_PROCID=0, SLURM_STEP_NUM_TASKS=4, SLURM_STEP_TASKS_PER_NODE=4,
          CUDA_VISIBLE_DEVICES="0,1"), "4 ranks on this host but only 2 GPU(s)"),
    (dict(OMPI_COMM_WORLD_RANK=2, OMPI_COMM_WORLD_SIZE=2), "out of range"),
])
def test_wrong_layouts_are_refused(vars, message):
    p = rank(**vars)
    assert p.returncode == 2, p.stdout + p.stderr
    assert "refusing layout" in p.stderr and message in p.stderr, p.stderr
    assert "payload ran" not in p.stdout


def test_one_gpu_per_task_bound_by_slurm_is_accepted():
    p = rank(SLURM_STEP_ID=0, SLURM_PROCID=1, SLURM_LOCALID=1, SLURM_STEP_NUM_TASKS=2,
             SLURM_STEP_TASKS_PER_NODE=2, SLURM_GPUS_PER_TASK=1, CUDA_VISIBLE_DEVICES="1")
    assert p.returncode == 0, p.stderr


def test_rank_log_gets_the_world_line(tmp_path):
    p = subprocess.run([str(RANK_SH), "echo", "payload ran"], capture_output=True, text=True,
                       env=clean_env(OMPI_COMM_WORLD_RANK=1, OMPI_COMM_WORLD_SIZE=2,
                                     CHIMERA_LOG_DIR=tmp_path / "logs"))
    assert p.returncode == 0
    text = (tmp_path / "logs" / "rank-1.log").read_text()
    assert "rank=1/2" in text and "payload ran" in text


def common(tmp_path, body, squeue_output="", **vars):
    """Runs `body` after sourcing common.sh, with a stub squeue printing `squeue_output`."""
    stub = tmp_path / "bin"
    stub.mkdir(exist_ok=True)
    (stub / "squeue").write_text(f"#!/bin/sh\necho '{squeue_output}'\n")
    (stub / "squeue").chmod(0o755)
    env = clean_env(SLURM_JOB_ID=42, **vars)
    env["PATH"] = f"{stub}:{env['PATH']}"
    return subprocess.run(["bash", "-c", f"set -euo pipefail; source {COMMON_SH}; {body}"],
                          capture_output=True, text=True, env=env)


@pytest.mark.parametrize("left,seconds", [("1-02:03:04", 93784), ("2:03:04", 7384), ("5:00", 300),
                                          ("45", 45), ("UNLIMITED", ""), ("", "")])
def test_time_left_parsing(tmp_path, left, seconds):
    p = common(tmp_path, "chimera_slurm_seconds_left", squeue_output=left)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == str(seconds)


def test_allocation_with_fewer_gpus_than_tasks_is_refused(tmp_path):
    p = common(tmp_path, "chimera_slurm_check_allocation", SLURM_GPUS_ON_NODE=4,
               SLURM_TASKS_PER_NODE="8(x2)")
    assert p.returncode == 2 and "two ranks would share a GPU" in p.stderr
    ok = common(tmp_path, "chimera_slurm_check_allocation", SLURM_GPUS_ON_NODE=8,
                SLURM_TASKS_PER_NODE="8(x2)")
    assert ok.returncode == 0, ok.stderr
    cpu = common(tmp_path, "chimera_slurm_check_allocation", SLURM_TASKS_PER_NODE="2")
    assert cpu.returncode == 0, cpu.stderr


def test_pipeline_dry_run_chains_the_stages(tmp_path):
    p = subprocess.run([str(PIPELINE_SH), "--config", "configs/tiny.yaml", "--run-dir", "r",
                        "--sbatch", "--nodes=2 --time=1:00:00", "--dry-run", "--", "train.seed=3"],
                       capture_output=True, text=True, cwd=tmp_path, env=clean_env())
    assert p.returncode == 0, p.stderr
    lines = [line for line in p.stderr.splitlines() if line.startswith("sbatch")]
    assert len(lines) == 3
    for line, script in zip(lines, ("train-teacher", "build-cache", "distill")):
        assert f"launch/slurm/{script}.sbatch --config configs/tiny.yaml" in line
        assert "--nodes=2 --time=1:00:00" in line and line.rstrip().endswith("train.seed=3")
    assert f"distill.cache={tmp_path}/r/cache" in lines[2]
    assert f"distill.teacher_checkpoint={tmp_path}/r/teacher" in lines[1]


def test_rank_starts_the_command_with_sigusr1_ignored():
    # A SIGUSR1 that reaches a task before Chimera catches it (launch/signals.h) is dropped,
    # not fatal; Chimera installs its handler over the inherited "ignore".
    p = subprocess.run([str(RANK_SH), "grep", "^SigIgn:", "/proc/self/status"], capture_output=True,
                       text=True, env=clean_env())
    assert p.returncode == 0, p.stderr
    ignored = int(p.stdout.split("SigIgn:")[1].split()[0], 16)
    assert ignored & (1 << (10 - 1)), p.stdout  # SIGUSR1 = 10


def fake_step(tmp_path, body):
    """Stub `srun` / `scontrol` / `squeue` for chimera_slurm_stage. The stub srun is the step:
    it records each SIGUSR1 in tmp/step.log and runs `body` (bash) with $n = SIGUSR1s so far."""
    stub = tmp_path / "bin"
    stub.mkdir(exist_ok=True)
    log = tmp_path / "step.log"
    (stub / "srun").write_text(
        "#!/bin/bash\n"
        f"n=0; trap 'n=$((n + 1)); echo \"usr1 $n\" >>{log}' USR1\n"
        f"echo started >>{log}\n"
        f"for ((i = 0; i < 200; i++)); do {body}; sleep 0.05 & wait $! || true; done\n"
        "exit 0\n")
    (stub / "scontrol").write_text(f"#!/bin/sh\n[ \"$1\" = show ] || echo \"scontrol $*\" >>{log}\n")
    # squeue (asked for the time left before the step starts) also plays the preempting admin:
    # SIGUSR1 to the batch shell before the step exists.
    (stub / "squeue").write_text("#!/bin/sh\n[ -n \"$EARLY_USR1\" ] && kill -USR1 \"$BATCH_PID\"\n"
                                 "echo 10:00\n")
    for name in ("srun", "scontrol", "squeue"):
        (stub / name).chmod(0o755)
    return stub, log


def run_stage(tmp_path, stub, **vars):
    env = clean_env(SLURM_JOB_ID=42, SLURM_JOB_NAME="t", SLURM_NTASKS=2, SLURM_TASKS_PER_NODE=2,
                    CHIMERA_HOME=SOURCE_DIR, CHIMERA_BIN="/bin/true", CHIMERA_LOG_ROOT=tmp_path / "logs",
                    CHIMERA_SIGNAL_DELAY_S=1, **vars)
    env["PATH"] = f"{stub}:{env['PATH']}"
    return subprocess.run(["bash", "-c", f"set -euo pipefail; export BATCH_PID=$$; source {COMMON_SH};"
                                         " chimera_slurm_stage train-teacher"],
                          capture_output=True, text=True, env=env, timeout=60)


def test_sigusr1_before_the_step_is_forwarded_once_it_runs(tmp_path):
    # The job got its SIGUSR1 before the step existed (e.g. restarted with less time left than
    # the --signal lead): the batch shell must survive it and pass it on once the step runs.
    stub, log = fake_step(tmp_path, '[ "$n" -ge 1 ] && exit 75')
    p = run_stage(tmp_path, stub, EARLY_USR1=1)
    assert p.returncode == 0, p.stdout + p.stderr
    events = log.read_text().splitlines()
    assert events == ["started", "usr1 1", "scontrol requeue 42"], (events, p.stdout)
    assert "step exited 75" in p.stdout and "requeueing job 42" in p.stdout, p.stdout


def test_sigusr1_is_sent_again_while_the_step_runs(tmp_path):
    # A task that was still starting when the first SIGUSR1 came drops it (rank.sh ignores
    # SIGUSR1 until Chimera catches it): the batch shell repeats it until the step ends.
    stub, log = fake_step(tmp_path, '[ "$n" -ge 2 ] && exit 75')
    p = run_stage(tmp_path, stub, EARLY_USR1=1, CHIMERA_SIGNAL_REPEAT_S=1)
    assert p.returncode == 0, p.stdout + p.stderr
    events = log.read_text().splitlines()
    assert events == ["started", "usr1 1", "usr1 2", "scontrol requeue 42"], (events, p.stdout)


def test_step_exit_code_survives_signals_during_wait(tmp_path):
    # SIGUSR1 interrupts `wait`; the script waits again and reports the step's own exit code.
    stub, log = fake_step(tmp_path, '[ "$n" -ge 1 ] && exit 3')
    p = run_stage(tmp_path, stub, EARLY_USR1=1)
    assert p.returncode == 3, p.stdout + p.stderr
    assert "step exited 3" in p.stdout and "scontrol requeue" not in log.read_text()
