"""scripts/prior_baseline.py: accuracies of a model against the observation-blind predictors,
and its --gate, on a predictions.h5 written here with h5py (the eval's schema, hand-made poses)."""
import subprocess
import sys

import h5py
import numpy as np

from conftest import SOURCE_DIR

sys.path.insert(0, str(SOURCE_DIR / "scripts"))
import prior_baseline  # noqa: E402

SCRIPT = str(SOURCE_DIR / "scripts" / "prior_baseline.py")


def write_predictions(path, right_counts, queries=10, seq_len=10):
    """Queries alternate 3 m ahead and 3 m behind the agent, with no rotation: the identity pose
    and the best constant (the median, the origin) are 3 m off, wrong at every threshold. Model m
    is right (0.1 m / 1 deg off) on its first right_counts[m] queries, wrong (3 m / 120 deg) on
    the rest."""
    names = [f"model {m}" for m in range(len(right_counts))]
    rows = [(m, q) for m in range(len(names)) for q in range(queries)]
    good = np.array([q < right_counts[m] for m, q in rows])
    true_t = np.array([[3.0 if q % 2 == 0 else -3.0, 0.0, 0.0] for _, q in rows], np.float32)
    with h5py.File(path, "w") as f:
        f["model_names"] = np.array(names, dtype=h5py.string_dtype())
        f["model"] = np.array([m for m, _ in rows], np.int32)
        f["seq_len"] = np.full(len(rows), seq_len, np.int64)
        f["memory_step"] = np.full(len(rows), seq_len, np.int64)
        f["true_translation"] = true_t
        f["pred_translation"] = np.where(good[:, None], true_t, 0.0).astype(np.float32)
        f["true_rotation"] = np.tile(np.eye(3, dtype=np.float32).reshape(1, 9), (len(rows), 1))
        f["translation_error_m"] = np.where(good, 0.1, 3.0).astype(np.float32)
        f["rotation_error_deg"] = np.where(good, 1.0, 120.0).astype(np.float32)
    return path


def test_accuracies_against_predictors_that_ignore_the_observations(tmp_path):
    p = write_predictions(tmp_path / "p.h5", [6, 2])
    rows = prior_baseline.baseline_rows(p)
    assert [(r["name"], r["seq_len"], r["queries"]) for r in rows] == [("model 0", 10, 10), ("model 1", 10, 10)]
    assert rows[0]["model"] == [60.0] * 3 and rows[1]["model"] == [20.0] * 3
    for r in rows:
        assert r["identity"] == [0.0] * 3 and r["best_constant"] == [0.0] * 3
        assert abs(r["true_spread"] - 3.0) < 1e-5


def test_the_gate_passes_models_more_than_the_margin_above_the_prior(tmp_path):
    rows = prior_baseline.baseline_rows(write_predictions(tmp_path / "p.h5", [6, 2]))
    assert prior_baseline.gate_failures(rows, 19.9) == []
    # 20 % is not more than 20 points above 0 %: at the margin fails.
    assert prior_baseline.gate_failures(rows, 20) == [
        "model 1 at T = 10: 20.0 % at 2m/90° is not more than 20 points above the observation-blind 0.0 %"]
    assert len(prior_baseline.gate_failures(rows, 60)) == 2


def test_the_gate_exits_one_naming_the_file_and_each_failing_model(tmp_path):
    p = write_predictions(tmp_path / "p.h5", [6, 2])
    r = subprocess.run([sys.executable, SCRIPT, str(p), "--gate", "30"], capture_output=True, text=True)
    assert r.returncode == 1, r.stdout + r.stderr
    assert r.stderr.splitlines() == [f"prior_baseline: {p}: model 1 at T = 10: 20.0 % at 2m/90° is not more "
                                     "than 30 points above the observation-blind 0.0 %"]
    assert "model 0" in r.stdout and "model 1" in r.stdout  # the table is printed either way
    r = subprocess.run([sys.executable, SCRIPT, str(p), "--gate", "10"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stderr == "", r.stderr


def test_a_file_without_end_of_sequence_queries_is_a_one_line_error(tmp_path):
    p = write_predictions(tmp_path / "p.h5", [6])
    with h5py.File(p, "r+") as f:
        f["memory_step"][...] = 5  # only mid-sequence queries
    r = subprocess.run([sys.executable, SCRIPT, str(p), "--gate", "0"], capture_output=True, text=True)
    assert r.returncode == 1 and r.stderr.strip() == f"prior_baseline: {p}: no queries at memory_step == seq_len"
