"""Validation during training (validation.*) end to end on configs/tiny.yaml: every point of a
run's validation.jsonl is what `chimera eval` reports for the checkpoint saved at that step (teacher
and Kinaema student, 1 and 2 ranks); validation.patience ends a run at its plateau with a
checkpoint and exit 0, and a rerun keeps it; a run resumed from an earlier checkpoint, with the
curve file ahead of it, ends with the uninterrupted run's curve."""
import json
import shutil
import subprocess

import pytest

from conftest import CHIMERA_BIN, SOURCE_DIR, run_chimera

TINY = SOURCE_DIR / "configs" / "tiny.yaml"
MPIRUN = shutil.which("mpirun")
MPI_FLAGS = ["--oversubscribe", "--allow-run-as-root", "--mca", "btl", "self,vader,tcp",
             "--mca", "btl_vader_single_copy_mechanism", "none"]
VALIDATION = ["validation.every_steps=2", "validation.episodes=4", "validation.seq_len=24",
              "checkpoint.every_steps=2", "checkpoint.keep=10", "train.bf16=false"]


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """The tiny train and val splits."""
    root = tmp_path_factory.mktemp("validation")
    for split in ("train", "val"):
        result = run_chimera("simulate", "--config", TINY, f"data.split={split}", cwd=root)
        assert result.returncode == 0, result.stderr
    return root


def chimera(work, *args, ranks=1, check=True):
    command = [CHIMERA_BIN, *map(str, args)]
    if ranks > 1:
        command = [MPIRUN, *MPI_FLAGS, "-np", str(ranks), *command]
    result = subprocess.run(command, cwd=work, capture_output=True, text=True, timeout=600)
    if check:
        assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result


def curve(work, run):
    return [json.loads(line) for line in (work / run / "validation.jsonl").read_text().splitlines()]


def checkpoint_of(work, run, step):
    found = list((work / run).glob(f"**/step-{step:06d}"))
    assert len(found) == 1, found
    return found[0]


def eval_of(work, checkpoint, out):
    chimera(work, "eval", "--config", TINY, f"eval.checkpoints=[{checkpoint}]", "eval.split=val",
            "eval.seq_lens=[24]", "eval.episodes=4", f"eval.out={out}")
    table = json.loads((work / out / "results.json").read_text())["models"][0]["table"]
    assert [entry["seq_len"] for entry in table] == [24]
    return table[0]["accuracy"]


@pytest.mark.parametrize("stage, ranks", [("train-teacher", 1), ("distill", 1), ("train-teacher", 2)])
def test_every_point_is_chimera_eval_of_the_checkpoint_of_its_step(work, stage, ranks):
    if ranks > 1 and MPIRUN is None:
        pytest.skip("mpirun not installed")
    run = f"runs/{stage}-{ranks}"
    out_key = "train.out" if stage == "train-teacher" else "distill.out"
    extra = ["--baseline"] if stage == "distill" else []
    result = chimera(work, stage, *extra, "--config", TINY, "train.steps=4", *VALIDATION, f"{out_key}={run}",
                     ranks=ranks)
    points = curve(work, run)
    assert [p["step"] for p in points] == [2, 4]
    assert "validation @4: L_RPE" in result.stdout
    for p in points:
        accuracy = eval_of(work, checkpoint_of(work, run, p["step"]), f"{run}-eval-{p['step']}")
        assert p["episodes"] == 4 and p["seq_len"] == 24
        assert p["queries"] == accuracy["total"] > 0
        for name, within in zip(["1m_10deg", "1m_90deg", "2m_90deg"], accuracy["within"]):
            assert p["accuracy"][name] == pytest.approx(100.0 * within / accuracy["total"], abs=1e-9), name
        assert p["rpe_loss"] > 0


def test_patience_stops_the_run_at_its_plateau_and_a_rerun_keeps_it(work):
    # min_delta larger than any change: the second validation is no improvement, so patience 1 ends at step 4.
    common = ["--config", TINY, "train.steps=40", *VALIDATION, "validation.patience=1", "validation.min_delta=1e9",
              "train.out=runs/plateau"]
    result = chimera(work, "train-teacher", *common)
    assert "stopped at the validation plateau (best validation rpe_loss" in result.stdout, result.stdout
    assert [p["step"] for p in curve(work, "runs/plateau")] == [2, 4]
    checkpoint_of(work, "runs/plateau", 4)
    assert not list((work / "runs/plateau").glob("**/step-000006"))

    before = (work / "runs/plateau/validation.jsonl").read_text()
    again = chimera(work, "train-teacher", *common, "checkpoint.resume=auto")
    assert "resumed from" in again.stdout and "at step 4" in again.stdout
    assert "stopped at the validation plateau" in again.stdout
    assert "validation @" not in again.stdout  # no step ran, nothing was validated again
    assert (work / "runs/plateau/validation.jsonl").read_text() == before


def test_a_run_resumed_behind_its_curve_ends_with_the_uninterrupted_curve(work):
    common = ["--config", TINY, "train.steps=8", *VALIDATION]
    chimera(work, "train-teacher", *common, "train.out=runs/full")
    full = curve(work, "runs/full")
    assert [p["step"] for p in full] == [2, 4, 6, 8]
    # The same run, resumed from its step-4 checkpoint with the later points still in the file
    # (as after a crash between a validation and the next checkpoint).
    shutil.copytree(work / "runs/full", work / "runs/behind")
    chimera(work, "train-teacher", *common, "train.out=runs/behind",
            f"checkpoint.resume={checkpoint_of(work, 'runs/behind', 4)}")
    assert curve(work, "runs/behind") == full


def test_a_split_without_episodes_that_long_is_refused_before_training(work):
    result = chimera(work, "train-teacher", "--config", TINY, "train.steps=4", *VALIDATION, "validation.seq_len=1000",
                     "train.out=runs/too-long", check=False)
    assert result.returncode != 0
    assert "data.val (" in result.stderr and "no episode has 1000 steps" in result.stderr, result.stderr
    assert not (work / "runs/too-long/validation.jsonl").exists()
    missing = chimera(work, "train-teacher", "--config", TINY, "train.steps=4", *VALIDATION, "validation.data=nope.h5",
                      "train.out=runs/no-file", check=False)
    assert missing.returncode != 0 and "validation.data: nope.h5 does not exist" in missing.stderr, missing.stderr
