"""scripts/compare_models.py: the paired episode bootstrap of one model's accuracy minus
another's, on a predictions.h5 written here with h5py (the eval's schema, hand-made errors)."""
import subprocess
import sys

import h5py
import numpy as np
import pytest

from conftest import SOURCE_DIR

sys.path.insert(0, str(SOURCE_DIR / "scripts"))
import compare_models  # noqa: E402

SCRIPT = str(SOURCE_DIR / "scripts" / "compare_models.py")


def write_predictions(path, names, correct, episodes=4, queries=5, seq_len=10, skip=None):
    """correct[m][e]: whether model m's queries of episode e are right (0.1 m / 1 deg off) or
    wrong (3 m / 120 deg off: outside every threshold). skip=(m, e): model m has no queries of
    episode e (as if from another eval)."""
    rows = [(m, e) for m in range(len(names)) for e in range(episodes) for _ in range(queries) if (m, e) != skip]
    good = np.array([correct[m][e] for m, e in rows])
    with h5py.File(path, "w") as f:
        f["model_names"] = np.array(names, dtype=h5py.string_dtype())
        f["model"] = np.array([m for m, _ in rows], np.int32)
        f["episode"] = np.array([e for _, e in rows], np.int64)
        f["seq_len"] = np.full(len(rows), seq_len, np.int64)
        f["memory_step"] = np.full(len(rows), seq_len, np.int64)
        f["translation_error_m"] = np.where(good, 0.1, 3.0).astype(np.float32)
        f["rotation_error_deg"] = np.where(good, 1.0, 120.0).astype(np.float32)
    return path


def test_a_difference_on_every_episode_has_no_spread(tmp_path):
    # A right everywhere, B wrong everywhere: +100 points in every resample.
    p = write_predictions(tmp_path / "p.h5", ["Chimera (ours)", "Kinaema"], [[1] * 4, [0] * 4])
    (row,) = compare_models.compare(p, "Chimera", "Kinaema", samples=200)
    assert row["difference"] == [100.0] * 3 and row["low"] == [100.0] * 3 and row["high"] == [100.0] * 3
    assert row["ahead"] == [1.0] * 3 and row["episodes"] == 4 and row["queries"] == 20


def test_a_difference_on_half_the_episodes_is_half_with_an_interval_around_it(tmp_path):
    # B right only on episodes 0 and 1: A - B = 10 / 20 queries = +50 points; a resample of
    # episodes gives anything from 0 (only episodes 0, 1) to 100 (only 2, 3).
    p = write_predictions(tmp_path / "p.h5", ["Chimera (ours)", "Kinaema"], [[1] * 4, [1, 1, 0, 0]])
    (row,) = compare_models.compare(p, "Chimera (ours)", "Kinaema", samples=2000, seed=1)
    assert row["difference"] == [50.0] * 3
    for low, high in zip(row["low"], row["high"]):
        assert 0.0 <= low < 50.0 < high <= 100.0
    # Ahead unless all four draws are episodes 0 and 1: 1 - (1/2)^4.
    assert row["ahead"][0] == pytest.approx(1 - 0.5 ** 4, abs=0.03)
    # The same pair the other way round: the negated difference, the mirrored interval.
    (back,) = compare_models.compare(p, "Kinaema", "Chimera", samples=2000, seed=1)
    assert back["difference"] == [-50.0] * 3 and back["low"] == [-h for h in row["high"]]


def test_names_that_match_no_model_or_several_are_one_line_errors(tmp_path):
    p = write_predictions(tmp_path / "p.h5", ["Chimera (ours) [a]", "Chimera (ours) [b]", "Kinaema"],
                          [[1] * 4, [1] * 4, [0] * 4])
    for wanted, says in [("MooG", "'MooG' names no model"), ("Chimera", "'Chimera' names several")]:
        r = subprocess.run([sys.executable, SCRIPT, str(p), wanted, "Kinaema"], capture_output=True, text=True)
        assert r.returncode != 0 and says in r.stderr and "models: Chimera (ours) [a]" in r.stderr, r.stderr
    r = subprocess.run([sys.executable, SCRIPT, str(p), "[b]", "Kinaema", "--markdown"], capture_output=True, text=True)
    assert r.returncode == 0 and "| 10 | 1m/10° | 100.0 | 0.0 | +100.0 | [+100.0, +100.0] | 100 % |" in r.stdout, r.stdout


def test_models_that_answered_different_queries_are_refused(tmp_path):
    p = write_predictions(tmp_path / "p.h5", ["Chimera (ours)", "Kinaema"], [[1] * 4, [0] * 4], skip=(1, 2))
    r = subprocess.run([sys.executable, SCRIPT, str(p), "Chimera", "Kinaema"], capture_output=True, text=True)
    assert r.returncode != 0 and "answered different queries at T = 10" in r.stderr, r.stderr
