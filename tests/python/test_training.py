"""Training stages end to end on configs/tiny.yaml, with the real binary and a
real `mpirun`: the same global batch on 1, 2 and 3 ranks gives the same
parameters; a run stopped by SIGTERM (or killed with -9) and resumed ends
exactly where the uninterrupted run ends; the Kinaema baseline is distillation
with lambda = 0; losses go down; `chimera eval` gives the same numbers (memory
stability included) on 1 and 2 ranks, and its predictions.h5, read with h5py,
holds the errors and accuracies of results.json."""
import json
import os
import pty
import re
import shutil
import signal
import subprocess
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from conftest import CHIMERA_BIN, SOURCE_DIR, run_chimera

TINY = SOURCE_DIR / "configs" / "tiny.yaml"
MPIRUN = shutil.which("mpirun")
MPI_FLAGS = ["--oversubscribe", "--allow-run-as-root", "--mca", "btl", "self,vader,tcp",
             "--mca", "btl_vader_single_copy_mechanism", "none"]


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """A directory with the tiny train split simulated into it."""
    root = tmp_path_factory.mktemp("training")
    result = run_chimera("simulate", "--config", TINY, "data.split=train", cwd=root)
    assert result.returncode == 0, result.stderr
    return root


def chimera_cmd(*args, ranks=1):
    command = [CHIMERA_BIN, *map(str, args)]
    return [MPIRUN, *MPI_FLAGS, "-np", str(ranks), *command] if ranks > 1 else command


def train(work, stage, *overrides, ranks=1):
    result = subprocess.run(chimera_cmd(stage, "--config", TINY, *overrides, ranks=ranks), cwd=work,
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    return result


# AdamW with the paper's eps = 1e-15 turns float-rounding noise into full-size
# steps for parameters whose true gradient is zero (the key part of every qkv
# bias: softmax ignores it), so runs that sum gradients in a different order
# drift apart there by ~lr per step while every other weight agrees to 1e-8.
# Equivalence tests across world sizes use eps = 1e-6, which keeps those
# updates at rounding level.
EQUIVALENCE = ["optim.eps=1e-6", "train.bf16=false"]


def max_abs_diff(work, a, b):
    result = run_chimera("checkpoint", "diff", a, b, cwd=work)
    assert result.returncode == 0, result.stderr
    return float(re.search(r"max_abs_diff: (\S+)", result.stdout).group(1))


@pytest.fixture(scope="module")
def teacher(work):
    train(work, "train-teacher", "train.steps=4", "train.out=runs/teacher")
    return "runs/teacher"


@pytest.mark.skipif(MPIRUN is None, reason="mpirun not installed")
@pytest.mark.parametrize("ranks, batch", [(2, 4), (3, 6)])
def test_teacher_on_n_ranks_equals_one_rank(work, ranks, batch):
    common = ["train.steps=3", f"train.batch_size={batch}", *EQUIVALENCE]
    train(work, "train-teacher", *common, f"train.out=runs/t1-{ranks}")
    train(work, "train-teacher", *common, f"train.out=runs/tn-{ranks}", ranks=ranks)
    assert max_abs_diff(work, f"runs/t1-{ranks}", f"runs/tn-{ranks}") <= 1e-5


@pytest.mark.skipif(MPIRUN is None, reason="mpirun not installed")
@pytest.mark.parametrize("stage, before, after", [("train-teacher", 2, 1), ("train-teacher", 1, 2), ("distill", 2, 1)])
def test_a_run_resumed_on_another_number_of_ranks_ends_as_the_uninterrupted_one(work, stage, before, after):
    """Stopped after its first step on `before` ranks (train.max_minutes), resumed on `after`: the
    global batch and the sampler's position carry over, so it ends where `after` ranks end
    uninterrupted (to the rounding of a different reduction order)."""
    name = f"runs/ws-{stage}-{before}-{after}"
    out = "train.out" if stage == "train-teacher" else "distill.out"
    common = [*(["--baseline"] if stage == "distill" else []), "train.steps=6", "train.batch_size=4", *EQUIVALENCE]
    stopped = subprocess.run(chimera_cmd(stage, "--config", TINY, *common, "train.max_minutes=1e-6", f"{out}={name}",
                                         ranks=before),
                             cwd=work, capture_output=True, text=True, timeout=600)
    assert stopped.returncode == 75, stopped.stdout[-1000:] + stopped.stderr[-1000:]
    resumed = train(work, stage, *common, f"{out}={name}", "checkpoint.resume=auto", ranks=after)
    assert f"the checkpoint was written by {before} rank(s), this run has {after}" in resumed.stdout, resumed.stdout
    train(work, stage, *common, f"{out}={name}-full", ranks=after)
    assert max_abs_diff(work, name, f"{name}-full") <= 1e-5


@pytest.mark.skipif(MPIRUN is None, reason="mpirun not installed")
def test_timestep_offsets_odometry_dropout_and_world_scale_are_per_sample_and_rank_independent(work):
    """The teacher's training augmentations of issue 28 (random timestep offsets on the age index,
    odometry dropout, the world-scale ablation): drawn per sample from (seed, step, episode), so 2 ranks train exactly as 1;
    and each changes the training (a run without it ends elsewhere)."""
    common = ["train.steps=3", "train.batch_size=4", *EQUIVALENCE, "model.teacher.timestep_index=age",
              "model.encoder.odom_embed=linear", "model.encoder.odom_scale_m=0.1"]
    offsets, dropout = "train.timestep_offset_max=50", "train.odometry_dropout=0.3"
    scale = "train.translation_scale_max=3"
    train(work, "train-teacher", *common, offsets, dropout, scale, "train.out=runs/aug-1")
    train(work, "train-teacher", *common, offsets, dropout, scale, "train.out=runs/aug-2", ranks=2)
    train(work, "train-teacher", *common, offsets, scale, "train.out=runs/aug-no-dropout")
    train(work, "train-teacher", *common, dropout, scale, "train.out=runs/aug-no-offsets")
    train(work, "train-teacher", *common, offsets, dropout, "train.out=runs/aug-no-scale")
    assert max_abs_diff(work, "runs/aug-1", "runs/aug-2") <= 1e-5
    assert max_abs_diff(work, "runs/aug-1", "runs/aug-no-dropout") > 1e-4
    assert max_abs_diff(work, "runs/aug-1", "runs/aug-no-offsets") > 1e-4
    assert max_abs_diff(work, "runs/aug-1", "runs/aug-no-scale") > 1e-4


@pytest.mark.skipif(MPIRUN is None, reason="mpirun not installed")
@pytest.mark.parametrize("queries", [4, 0])  # 0: the paper's density, every frame a query (one shared goal encoding)
def test_distillation_on_two_ranks_equals_one_rank(work, teacher, queries):
    common = ["train.steps=3", "distill.teacher=live", f"distill.teacher_checkpoint={teacher}",
              f"distill.queries={queries}", *EQUIVALENCE]
    train(work, "distill", *common, f"distill.out=runs/d1-q{queries}")
    train(work, "distill", *common, f"distill.out=runs/d2-q{queries}", ranks=2)
    assert max_abs_diff(work, f"runs/d1-q{queries}", f"runs/d2-q{queries}") <= 1e-5


@pytest.mark.skipif(MPIRUN is None, reason="mpirun not installed")
def test_graph_rollout_trains_as_the_models_own_updates_on_one_and_two_ranks(work, teacher):
    """train.graph_rollout=on runs each recurrent update as the graphed node's eager bodies on the
    CPU (recompute + vjp, parameter gradients handed to autograd by one sink node per piece, so the
    reducer's hooks see them): the same weights as the model's own updates, also across 2 ranks."""
    common = ["train.steps=3", "distill.teacher=live", f"distill.teacher_checkpoint={teacher}", *EQUIVALENCE]
    train(work, "distill", *common, "train.graph_rollout=off", "distill.out=runs/g-off")
    train(work, "distill", *common, "train.graph_rollout=on", "distill.out=runs/g-on")
    train(work, "distill", *common, "train.graph_rollout=on", "distill.out=runs/g-on2", ranks=2)
    assert max_abs_diff(work, "runs/g-off", "runs/g-on") <= 1e-5
    assert max_abs_diff(work, "runs/g-off", "runs/g-on2") <= 1e-5
    # ...and the weights did move (the comparison is not between untrained students).
    train(work, "distill", *common, "train.steps=1", "distill.out=runs/g-1step")
    assert max_abs_diff(work, "runs/g-off", "runs/g-1step") > 1e-4


def test_baseline_is_distillation_with_lambda_zero(work, teacher):
    train(work, "distill", "train.steps=3", "distill.weight=0", f"distill.teacher_checkpoint={teacher}",
          "distill.out=runs/lambda0")
    train(work, "distill", "--baseline", "train.steps=3", "distill.out=runs/baseline")
    assert max_abs_diff(work, "runs/lambda0", "runs/baseline") == 0.0
    # ...and distillation with lambda > 0 does change the student.
    train(work, "distill", "train.steps=3", "distill.teacher=live", f"distill.teacher_checkpoint={teacher}",
          "distill.out=runs/lambda1")
    assert max_abs_diff(work, "runs/lambda1", "runs/baseline") > 0.0


def test_distillation_refuses_a_missing_teacher(work):
    result = run_chimera("distill", "--config", TINY, "distill.teacher=live", "distill.teacher_checkpoint=runs/none",
                         cwd=work)
    assert result.returncode == 2
    assert "runs/none" in result.stderr


def logged_losses(stdout):
    return [float(x) for x in re.findall(r"step \d+/\d+ loss (\S+)", stdout)]


def test_teacher_and_student_losses_go_down(work, teacher):
    # Same batches again and again (one episode, fixed seed): the loss must fall.
    result = train(work, "train-teacher", "train.steps=60", "train.batch_size=2", "data.episodes=2",
                   "train.min_len=8", "train.max_len=8", "train.out=runs/overfit-teacher", "optim.warmup_epochs=0")
    losses = logged_losses(result.stdout)
    assert sum(losses[-5:]) / 5 < 0.7 * sum(losses[:5]) / 5, losses
    result = train(work, "distill", "--baseline", "train.steps=60", "train.batch_size=2", "distill.min_len=8",
                   "distill.max_len=8", "distill.out=runs/overfit-student")
    losses = logged_losses(result.stdout)
    assert sum(losses[-5:]) / 5 < 0.7 * sum(losses[:5]) / 5, losses


def wait_for_line(process, pattern, timeout=120):
    """Reads the process's stdout until a line matches; returns all lines read."""
    lines, deadline = [], time.time() + timeout
    while time.time() < deadline:
        line = process.stdout.readline()
        if not line:
            break
        lines.append(line)
        if re.search(pattern, line):
            return lines
    raise AssertionError("never saw " + pattern + " in:\n" + "".join(lines))


# mpirun forwards SIGUSR1 to its ranks (SLURM's --signal=USR1 path); SIGTERM it
# turns into killing the job.
@pytest.mark.parametrize("how, ranks", [("sigterm", 1), ("kill9", 1), ("sigusr1", 2)])
def test_stopped_and_resumed_run_equals_uninterrupted(work, how, ranks):
    if ranks > 1 and MPIRUN is None:
        pytest.skip("mpirun not installed")
    common = ["train.steps=120", "checkpoint.every_steps=4", "checkpoint.keep=2", "train.bf16=false"]
    full, cut = f"runs/full-{how}-{ranks}", f"runs/cut-{how}-{ranks}"
    train(work, "train-teacher", *common, f"train.out={full}", ranks=ranks)

    process = subprocess.Popen(chimera_cmd("train-teacher", "--config", TINY, *common, f"train.out={cut}",
                                           "train.log_every=1", ranks=ranks),
                               cwd=work, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        wait_for_line(process, r"step (9|1\d)/120")  # past at least two checkpoints
        process.send_signal({"sigterm": signal.SIGTERM, "sigusr1": signal.SIGUSR1, "kill9": signal.SIGKILL}[how])
        rest, _ = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
    if how != "kill9":
        assert process.returncode == 75, rest  # checkpointed: the requeue code
        assert "stopped with a checkpoint" in rest
    else:
        assert process.returncode == -signal.SIGKILL
    resumed = train(work, "train-teacher", *common, f"train.out={cut}", "checkpoint.resume=auto", ranks=ranks)
    assert "resumed from" in resumed.stdout
    assert "config changed" not in resumed.stdout, resumed.stdout  # same settings: nothing to report
    diff = max_abs_diff(work, full, cut)
    assert diff == 0.0 if ranks == 1 else diff <= 1e-6


def parent_pid(pid):
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
    except (OSError, IndexError, ValueError):
        return 0


def rank_pid(launcher_pid, rank):
    """PID of the process of `rank` below mpirun `launcher_pid` (other tests may run other jobs)."""
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            environ = (proc / "environ").read_bytes().split(b"\0")
        except OSError:
            continue
        if f"OMPI_COMM_WORLD_RANK={rank}".encode() not in environ:
            continue
        pid = int(proc.name)
        while pid > 1 and pid != launcher_pid:
            pid = parent_pid(pid)
        if pid == launcher_pid:
            return int(proc.name)
    return None


@pytest.mark.skipif(MPIRUN is None, reason="mpirun not installed")
def test_a_killed_rank_ends_the_job_naming_it(work):
    """kill -9 of rank 1 mid-run: the job ends well within distributed.timeout_s, non-zero, and
    the output names rank 1 (mpirun reports the dead process; the survivor does not hang)."""
    process = subprocess.Popen(chimera_cmd("train-teacher", "--config", TINY, "train.steps=100000",
                                           "train.log_every=1", "train.out=runs/killed-rank",
                                           "distributed.timeout_s=120", ranks=2),
                               cwd=work, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        seen = wait_for_line(process, r"step \d+/100000")
        victim = rank_pid(process.pid, 1)
        assert victim is not None, "no rank-1 process found under mpirun"
        os.kill(victim, signal.SIGKILL)
        start = time.time()
        rest, _ = process.communicate(timeout=120)
        elapsed = time.time() - start
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode != 0
    assert elapsed < 30  # well within distributed.timeout_s = 120: nobody waited for the dead rank
    assert re.search(r"process rank 1 .*exited on signal 9", "".join(seen) + rest), rest[-2000:]


def per_tensor_diffs(work, a, b):
    """{tensor name: max |a - b|} from `chimera checkpoint diff --per-tensor`."""
    result = run_chimera("checkpoint", "diff", a, b, "--per-tensor", cwd=work)
    assert result.returncode == 0, result.stderr
    return {line.split()[0]: float(line.split()[-1]) for line in result.stdout.splitlines() if line.strip()}


def test_frozen_encoders_stay_at_their_initial_weights_while_the_rest_trains(work):
    """model.encoder.freeze: every ViT (observation and goal encoders) keeps its weights through
    training (AdamW and the reducer skip them), every other tensor moves. Weights start from
    train.seed, so runs of 2 and 4 steps share the frozen tensors exactly."""
    for freeze in ("true", "false"):
        for steps in (2, 4):
            train(work, "train-teacher", f"model.encoder.freeze={freeze}", f"train.steps={steps}",
                  f"train.out=runs/freeze-{freeze}-{steps}")
    frozen = per_tensor_diffs(work, "runs/freeze-true-2", "runs/freeze-true-4")
    vit = {name for name in frozen if ".vit." in name or ".goal_encoder." in name}
    assert vit and len(vit) < len(frozen)
    assert all(frozen[name] == 0.0 for name in vit), {n: frozen[n] for n in vit if frozen[n] != 0.0}
    assert all(frozen[name] > 0.0 for name in frozen if name not in vit)
    trained = per_tensor_diffs(work, "runs/freeze-false-2", "runs/freeze-false-4")
    assert sum(trained[name] > 0.0 for name in vit) > len(vit) // 2  # unfrozen, the encoders train too


def test_max_minutes_checkpoints_and_exits_with_the_requeue_code(work):
    result = subprocess.run(chimera_cmd("train-teacher", "--config", TINY, "train.steps=50", "train.max_minutes=1e-6",
                                        "train.out=runs/max-minutes"), cwd=work, capture_output=True, text=True,
                            timeout=600)
    assert result.returncode == 75, result.stdout[-1000:] + result.stderr[-1000:]
    info = run_chimera("checkpoint", "info", "runs/max-minutes", "--json", cwd=work)
    assert info.returncode == 0, info.stderr
    assert json.loads(info.stdout)["step"] == 1  # stopped (and saved) after its first step


def test_a_second_run_in_the_same_folder_is_refused_naming_the_first(work):
    """Two processes on one run folder would interleave its files (one's config.yaml, the other's
    `latest`): the second is refused at once, naming the first, and writes nothing."""
    common = ["--config", TINY, "train.out=runs/locked", "train.log_every=1"]
    first = subprocess.Popen(chimera_cmd("train-teacher", *common, "train.steps=100000"), cwd=work,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        wait_for_line(first, r"step 1/100000")
        second = subprocess.run(chimera_cmd("train-teacher", *common, "train.steps=4"), cwd=work,
                                capture_output=True, text=True, timeout=120)
        assert second.returncode != 0
        assert f"run folder: runs/locked is in use by pid {first.pid} on " in second.stderr, second.stderr
        assert len(second.stderr.strip().splitlines()) == 1, second.stderr
        assert "step 1/4" not in second.stdout
        assert "steps: 100000" in (work / "runs/locked/config.yaml").read_text()  # still the first run's
    finally:
        first.kill()
        first.wait(timeout=30)
    # The kernel dropped the lock with its holder (a SIGKILL leaves the .lock file behind): the folder is free.
    resumed = train(work, "train-teacher", "train.out=runs/locked", "train.steps=2", "checkpoint.resume=auto")
    assert "finished" in resumed.stdout


def test_a_fresh_run_in_a_folder_with_checkpoints_is_refused_before_it_writes(work, teacher):
    """Without checkpoint.resume a rerun would mix its checkpoints with the earlier run's and prune
    those (checkpoint.keep): it is refused with exit 2, and the folder's config.yaml is untouched."""
    before = (work / teacher / "config.yaml").read_text()
    result = subprocess.run(chimera_cmd("train-teacher", "--config", TINY, "train.steps=6", f"train.out={teacher}"),
                            cwd=work, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stdout[-1000:] + result.stderr[-1000:]
    assert f"{teacher} holds checkpoints of an earlier run (up to step 4): continue it with checkpoint.resume=auto" \
        in result.stderr, result.stderr
    assert (work / teacher / "config.yaml").read_text() == before


def run_on_a_terminal(command, cwd, **env):
    """(exit code, output) of `command` with a pseudo-terminal as stdout and stderr."""
    master, slave = pty.openpty()
    process = subprocess.Popen(command, cwd=cwd, stdin=subprocess.DEVNULL, stdout=slave, stderr=slave,
                               env=dict(os.environ, **env))
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:  # EIO: the terminal's last writer is gone
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    return process.wait(timeout=120), b"".join(chunks).decode()


PLAIN_LINE = re.compile(r"^\d\d:\d\d:\d\d \[teacher\] step \d+/6 loss \S+ \(mim \S+ rpe \S+\) \|g\| \S+ [\d.]+ seq/s.* eta ")


@pytest.mark.parametrize("launch", ["terminal", "mpirun", "forced-plain"])
def test_progress_is_a_bar_on_a_terminal_and_timestamped_lines_under_a_launcher(work, launch):
    """On a terminal the progress line is redrawn in place; under mpirun (whose ranks may get a
    pseudo-terminal, yet their output ends in files) and with CHIMERA_LOG_FORMAT=plain every
    progress line is its own, timestamped, under 100 columns."""
    if launch == "mpirun" and MPIRUN is None:
        pytest.skip("mpirun not installed")
    command = chimera_cmd("train-teacher", "--config", TINY, "train.steps=6", "train.log_every=2",
                          f"train.out=runs/log-{launch}", ranks=2 if launch == "mpirun" else 1)
    env = {"CHIMERA_LOG_FORMAT": "plain"} if launch == "forced-plain" else {}
    rc, output = run_on_a_terminal(command, work, **env)
    assert rc == 0, output[-3000:]
    if launch == "terminal":
        assert "\r\x1b[K[" in output and "] [teacher] step 6/6" in output
        return
    assert "\r" not in output.replace("\r\n", "\n") and "\x1b[" not in output
    lines = [line for line in output.replace("\r\n", "\n").splitlines() if "[teacher] step" in line]
    assert [int(re.search(r"step (\d+)/6", line).group(1)) for line in lines] == [2, 4, 6], output
    for line in lines:
        assert PLAIN_LINE.match(line), line
        assert len(line) <= 100, (len(line), line)
    assert re.search(r"^\d\d:\d\d:\d\d \[teacher\] finished 6 steps", output, re.M), output


def test_a_resume_with_other_settings_says_which_changed(work, teacher):
    """Resuming with other settings is allowed (a curriculum's next phase, a longer run), and
    the resume line names every changed key with its old and new value."""
    shutil.copytree(work / teacher, work / "runs/teacher-resumed")
    resumed = train(work, "train-teacher", "train.steps=6", "train.max_len=24", "checkpoint.resume=auto",
                    "train.out=runs/teacher-resumed")
    line = next(line for line in resumed.stdout.splitlines() if "resumed from" in line)
    assert line.endswith("at step 4; config changed since that checkpoint: train.max_len 32 -> 24, "
                         "train.steps 4 -> 6, train.out runs/teacher -> runs/teacher-resumed"), line


def test_distillation_leaves_the_teacher_untouched(work, teacher):
    before = run_chimera("checkpoint", "info", teacher, "--json", cwd=work).stdout
    train(work, "distill", "train.steps=2", "distill.teacher=live", f"distill.teacher_checkpoint={teacher}",
          "distill.out=runs/untouched")
    assert run_chimera("checkpoint", "info", teacher, "--json", cwd=work).stdout == before
    assert max_abs_diff(work, teacher, teacher) == 0.0


@pytest.fixture(scope="module")
def evals(work, teacher):
    """`chimera eval` of the teacher and a Kinaema student on the tiny test split,
    with predictions.h5: on 1 rank (runs/eval1) and, with mpirun, on 2 (runs/eval2)."""
    test_split = run_chimera("simulate", "--config", TINY, "data.split=test", "data.forward_m=0.25",
                             "data.turn_deg=10", cwd=work)
    assert test_split.returncode == 0, test_split.stderr
    train(work, "distill", "--baseline", "train.steps=2", "distill.out=runs/eval-student")
    common = [f"eval.checkpoints=[{teacher},runs/eval-student]", "eval.save_predictions=true"]
    train(work, "eval", *common, "eval.out=runs/eval1")
    if MPIRUN is not None:
        train(work, "eval", *common, "eval.out=runs/eval2", ranks=2)
    return work / "runs"


def results_of(evals, name):
    return json.loads((evals / name / "results.json").read_text())


@pytest.mark.skipif(MPIRUN is None, reason="mpirun not installed")
def test_eval_on_two_ranks_equals_one_rank(evals):
    one, two = results_of(evals, "eval1"), results_of(evals, "eval2")
    assert [m["kind"] for m in one["models"]] == ["teacher", "kinaema"]
    for a, b in zip(one["models"], two["models"]):
        assert a["table"] == b["table"]
        assert a["matrix"]["cells"] == b["matrix"]["cells"]
        assert a["query_age"] == b["query_age"]
        assert a["encoded_length"] == b["encoded_length"]
        assert sum(entry["accuracy"]["total"] for entry in a["table"]) > 0
        # Memory stability from every rank's episodes, summed in episode order: bit for bit.
        assert a["stability"] == b["stability"], a["name"]
        # ...and from all of the episodes, not rank 0's share.
        assert a["stability"]["episodes"] == one["settings"]["episodes"] > 1
        assert a["stability"]["steps"] and all(n > 0 for n in a["stability"]["normalized_update_norm"])
    teacher, student = one["models"][0]["stability"], one["models"][1]["stability"]
    longest = max(one["settings"]["seq_lens"])
    assert teacher["sampling"] == "prefixes" and teacher["steps"] == one["models"][0]["encoded_length"]["steps"]
    assert student["sampling"] == "every_step" and student["steps"] == list(range(1, longest + 1))
    assert student["token_change_episodes"] == one["settings"]["episodes"]
    assert sum(student["token_change_counts"]) == student["episodes"] * student["tokens"]
    assert two["settings"]["world_size"] == 2
    for figure in ["fig1_accuracy_vs_query_age.png", "fig3_accuracy_matrix.png", "fig4_memory_stability.png"]:
        assert (evals / "eval2/figures" / figure).stat().st_size > 1000


PREDICTION_COLUMNS = {"model": 1, "episode": 1, "seq_len": 1, "memory_step": 1, "query_step": 1,
                      "pred_translation": 3, "pred_rotation": 9, "true_translation": 3, "true_rotation": 9,
                      "translation_error_m": 1, "rotation_error_deg": 1}


def read_predictions(path):
    with h5py.File(path, "r") as f:
        assert f.attrs["schema"] in ("chimera.predictions", b"chimera.predictions")
        names = list(f["model_names"].asstr()[:])
        data = {name: f[name][:] for name in PREDICTION_COLUMNS}
    return names, data


def rotation_error_deg(pred9, true9):
    """The geodesic angle after projecting the raw prediction onto SO(3) (models/pose.cpp), in numpy."""
    u, _, vt = np.linalg.svd(pred9.reshape(-1, 3, 3).astype(np.float64))
    d = np.ones((len(u), 3))
    d[:, 2] = np.sign(np.linalg.det(u @ vt))
    projected = (u * d[:, None, :]) @ vt
    rel = np.transpose(projected, (0, 2, 1)) @ true9.reshape(-1, 3, 3).astype(np.float64)
    return np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))


def counts(data, rows, thresholds):
    """ACC counts of results.json ({"within", "total"}) for the selected rows, from the stored errors."""
    t, r = data["translation_error_m"][rows], data["rotation_error_deg"][rows]
    return {"within": [int(((t < th["metres"]) & (r < th["degrees"])).sum()) for th in thresholds],
            "total": int(rows.sum())}


def same_counts(expected, acc):
    return {"within": acc["within"], "total": acc["total"]} == expected


def quat_to_matrix(q):
    """(N, 4) unit quaternions (w, x, y, z) -> (N, 3, 3), written out as a user's script would."""
    w, x, y, z = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    return np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                     2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                     2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=1).reshape(-1, 3, 3)


def test_eval_ground_truth_is_the_query_pose_in_the_agent_frame_from_the_episode_file(work, evals):
    """Independently of the eval's own pose code: with observed-frame queries, each query's true
    pose in predictions.h5 is R_m^T (t_q - t_m) and R_m^T R_q from the test file's absolute poses of
    the memory step m and the query step q (a wrong transform, frame or off-by-one fails here)."""
    train(work, "eval", f"eval.checkpoints=[{evals / 'eval-student'}]", "eval.save_predictions=true",
          "eval.queries=observed", "eval.episodes=3", "eval.out=runs/eval-observed")
    with h5py.File(work / "runs/eval-observed/predictions.h5", "r") as f:
        episode, memory_step, query_step = f["episode"][()], f["memory_step"][()], f["query_step"][()]
        true_t, true_r = f["true_translation"][()], f["true_rotation"][()].reshape(-1, 3, 3)
    with h5py.File(work / "datasets/tiny/test.h5", "r") as f:
        poses = f["frames/pose"][()].astype(np.float64)  # (episodes, T, 7) absolute
    agent, query = poses[episode, memory_step - 1], poses[episode, query_step - 1]
    r_agent, r_query = quat_to_matrix(agent[:, 3:]), quat_to_matrix(query[:, 3:])
    expected_t = np.einsum("nji,nj->ni", r_agent, query[:, :3] - agent[:, :3])
    expected_r = np.einsum("nji,njk->nik", r_agent, r_query)
    assert len(episode) > 100 and len(set(memory_step.tolist())) > 2
    np.testing.assert_allclose(true_t, expected_t, atol=1e-5)
    np.testing.assert_allclose(true_r, expected_r, atol=1e-5)
    assert np.abs(expected_t).max() > 0.5  # the agent moved: the check is not between zeros


def test_empty_cells_have_no_accuracy_in_results_json(evals):
    cells = [cell for m in results_of(evals, "eval1")["models"] for row in m["matrix"]["cells"] for cell in row]
    empty = [c for c in cells if c["total"] == 0]
    assert empty and len(empty) < len(cells)  # the matrix's cells past its memory step hold no query
    assert all(c["percent"] == [None, None, None] and c["within"] == [0, 0, 0] for c in empty)
    assert all(None not in c["percent"] for c in cells if c["total"] > 0)


def test_eval_predictions_h5_matches_results_json(evals):
    results = results_of(evals, "eval1")
    names, data = read_predictions(evals / "eval1" / "predictions.h5")
    assert names == [m["name"] for m in results["models"]]
    with h5py.File(evals / "eval1" / "predictions.h5", "r") as f:  # provenance, as results.json has it
        assert f.attrs["chimera_version"] == results["chimera_version"]
        assert list(f["model_checkpoint_sha256"].asstr()[:]) == [m["checkpoint"]["sha256"] for m in results["models"]]
    assert not list((evals / "eval1").glob("*.tmp"))
    n = len(data["model"])
    assert n > 0
    for name, width in PREDICTION_COLUMNS.items():
        assert data[name].shape == ((n,) if width == 1 else (n, width)), name
    assert set(np.unique(data["model"])) == {0, 1}
    assert set(np.unique(data["seq_len"])) == set(results["settings"]["seq_lens"])
    assert (data["memory_step"] <= data["seq_len"]).all() and (data["query_step"] <= data["memory_step"]).all()

    # The stored errors are those of the stored prediction and ground truth (float32 storage).
    np.testing.assert_allclose(np.linalg.norm(data["pred_translation"].astype(np.float64) -
                                                data["true_translation"], axis=1),
                                data["translation_error_m"], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(rotation_error_deg(data["pred_rotation"], data["true_rotation"]),
                                data["rotation_error_deg"], atol=0.05)
    # The ground-truth rotations are rotations.
    true_r = data["true_rotation"].reshape(-1, 3, 3).astype(np.float64)
    np.testing.assert_allclose(true_r @ np.transpose(true_r, (0, 2, 1)), np.broadcast_to(np.eye(3), true_r.shape),
                                atol=1e-5)

    # Every accuracy of results.json, recounted from the rows.
    thresholds, longest = results["thresholds"], max(results["settings"]["seq_lens"])
    for index, m in enumerate(results["models"]):
        mine = data["model"] == index
        for entry in m["table"]:  # Table 1: memory M_T of episodes evaluated at T
            rows = mine & (data["seq_len"] == entry["seq_len"]) & (data["memory_step"] == entry["seq_len"])
            assert same_counts(counts(data, rows, thresholds), entry["accuracy"]), (m["name"], entry["seq_len"])
        at_longest = mine & (data["seq_len"] == longest)
        for step, acc in zip(m["encoded_length"]["steps"], m["encoded_length"]["accuracy"]):
            assert same_counts(counts(data, at_longest & (data["memory_step"] == step), thresholds), acc), step
        matrix = m["matrix"]
        edges = matrix["query_step_edges"]
        for i, step in enumerate(matrix["memory_steps"]):
            for j, acc in enumerate(matrix["cells"][i]):
                rows = (at_longest & (data["memory_step"] == step) & (data["query_step"] > edges[j]) &
                        (data["query_step"] <= edges[j + 1]))
                assert same_counts(counts(data, rows, thresholds), acc), (m["name"], step, j)
        qa = m["query_age"]
        edges = qa["query_step_edges"]
        for j, acc in enumerate(qa["bins"]):
            rows = (at_longest & (data["memory_step"] == qa["memory_step"]) & (data["query_step"] > edges[j]) &
                    (data["query_step"] <= edges[j + 1]))
            assert same_counts(counts(data, rows, thresholds), acc), (m["name"], "query age", j)


@pytest.mark.skipif(MPIRUN is None, reason="mpirun not installed")
def test_eval_predictions_of_two_ranks_are_those_of_one(evals):
    """Two ranks write predictions.h5 and predictions-rank1.h5; together they hold the 1-rank rows."""
    _, one = read_predictions(evals / "eval1" / "predictions.h5")
    parts = [read_predictions(evals / "eval2" / f)[1] for f in ("predictions.h5", "predictions-rank1.h5")]
    assert all(len(p["model"]) > 0 for p in parts)
    two = {name: np.concatenate([p[name] for p in parts]) for name in PREDICTION_COLUMNS}
    # lexsort is stable (the last key is the primary one): rows of one (model, seq_len, episode,
    # memory step) come from one rank, in the order both runs wrote them.
    keys = ("memory_step", "episode", "seq_len", "model")

    def ordered(d):
        order = np.lexsort([d[k] for k in keys])
        return {name: d[name][order] for name in PREDICTION_COLUMNS}

    one, two = ordered(one), ordered(two)
    # Each rank runs other batch sizes, so float32 sums round differently (~1e-7 relative). The
    # angle is acos((tr - 1) / 2), which magnifies that by 1 / sin(angle): ~5e-5 deg at 140 deg,
    # up to ~0.03 deg near 0 deg; a row of another query or episode would be off by degrees.
    for name in PREDICTION_COLUMNS:
        atol = 0.05 if name == "rotation_error_deg" else 1e-5
        np.testing.assert_allclose(two[name], one[name], rtol=0, atol=atol, err_msg=name)
