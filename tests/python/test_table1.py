"""scripts/table1.py on real `chimera eval` folders of the tiny pipeline (teacher, Kinaema and
Chimera, under the test-shift motion and the training motion): every accuracy, query count and
prior in table1.json is what a user's own numpy over predictions.h5 gives, the Chimera - Kinaema
interval is compare_models.py's, the checkpoint hashes are results.json's, and table1.md puts the
paper's numbers beside the test-shift rows only."""
import json
import subprocess
import sys

import h5py
import numpy as np
import pytest

from conftest import SOURCE_DIR, run_chimera

TINY = SOURCE_DIR / "configs" / "tiny.yaml"
SCRIPTS = SOURCE_DIR / "scripts"
sys.path.insert(0, str(SCRIPTS))
from compare_models import compare  # noqa: E402

THRESHOLDS = [(1.0, 10.0), (1.0, 90.0), (2.0, 90.0)]


def ok(result):
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    return result


@pytest.fixture(scope="module")
def evals(tmp_path_factory):
    work = tmp_path_factory.mktemp("table1")
    ok(run_chimera("simulate", "--config", TINY, "data.split=train", cwd=work))
    ok(run_chimera("simulate", "--config", TINY, "data.split=test", "data.forward_m=0.25", "data.turn_deg=10", cwd=work))
    ok(run_chimera("simulate", "--config", TINY, "data.split=val", cwd=work))
    ok(run_chimera("train-teacher", "--config", TINY, "train.steps=4", "train.out=runs/teacher", cwd=work))
    ok(run_chimera("distill", "--config", TINY, "--baseline", "train.steps=2", "distill.out=runs/kinaema", cwd=work))
    ok(run_chimera("distill", "--config", TINY, "train.steps=2", "distill.teacher=live",
                   "distill.teacher_checkpoint=runs/teacher", "distill.out=runs/chimera", cwd=work))
    common = ["eval.checkpoints=[runs/teacher,runs/kinaema,runs/chimera]", "eval.save_predictions=true",
              "eval.seq_lens=[24,48]"]
    ok(run_chimera("eval", "--config", TINY, *common, "eval.out=runs/eval", cwd=work))
    ok(run_chimera("eval", "--config", TINY, *common, "eval.split=val", "eval.out=runs/eval-train-motion", cwd=work))
    ok(subprocess.run([sys.executable, SCRIPTS / "table1.py", "--protocol", "test-shift=runs/eval",
                       "--protocol", "train-motion=runs/eval-train-motion", "--json", "table1.json",
                       "--markdown", "table1.md", "--samples", "500"], cwd=work, capture_output=True, text=True))
    return work


def own_numbers(predictions, model_index, seq_len):
    """Accuracies (%), query count and the better observation-blind prior, from predictions.h5 with numpy."""
    with h5py.File(predictions, "r") as f:
        sel = (f["model"][()] == model_index) & (f["seq_len"][()] == seq_len) & (f["memory_step"][()] == seq_len)
        t_err, r_err = f["translation_error_m"][()][sel], f["rotation_error_deg"][()][sel]
        true_t, true_r = f["true_translation"][()][sel], f["true_rotation"][()][sel].reshape(-1, 3, 3)
    acc = [100.0 * np.mean((t_err < m) & (r_err < d)) for m, d in THRESHOLDS]
    angle = np.degrees(np.arccos(np.clip((np.trace(true_r, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    identity = [100.0 * np.mean((np.linalg.norm(true_t, axis=1) < m) & (angle < d)) for m, d in THRESHOLDS]
    constant = np.linalg.norm(true_t - np.median(true_t, axis=0), axis=1)
    best_constant = [100.0 * np.mean((constant < m) & (angle < d)) for m, d in THRESHOLDS]
    return acc, int(sel.sum()), [max(a, b) for a, b in zip(identity, best_constant)]


@pytest.mark.parametrize("protocol, folder", [("test-shift", "eval"), ("train-motion", "eval-train-motion")])
def test_every_number_is_what_numpy_over_predictions_gives(evals, protocol, folder):
    table = json.loads((evals / "table1.json").read_text())
    by_len = table["protocols"][protocol]
    assert sorted(by_len, key=int) == ["24", "48"]
    predictions = evals / "runs" / folder / "predictions.h5"
    for seq_len in (24, 48):
        entry = by_len[str(seq_len)]
        assert sorted(entry["models"]) == ["Chimera", "Kinaema", "LBHT"]
        for index, label in enumerate(["LBHT", "Kinaema", "Chimera"]):  # eval.checkpoints' order
            acc, queries, prior = own_numbers(predictions, index, seq_len)
            assert entry["models"][label] == pytest.approx(acc, abs=1e-9), label
            assert entry["queries"] == queries > 0
            assert entry["prior"] == pytest.approx(prior, abs=1e-9)
        rows = {r["seq_len"]: r for r in compare(str(predictions), "Chimera", "Kinaema", 500, 0)}
        low, estimate, high = entry["chimera_minus_kinaema_2m90"]
        assert (low, estimate, high) == pytest.approx((rows[seq_len]["low"][2], rows[seq_len]["difference"][2],
                                                       rows[seq_len]["high"][2]))
        assert low <= estimate <= high


def test_checkpoints_are_those_evaluated_and_the_paper_sits_beside_the_test_shift_only(evals):
    table = json.loads((evals / "table1.json").read_text())
    results = json.loads((evals / "runs/eval/results.json").read_text())
    assert table["checkpoints"] == {
        {"teacher": "LBHT", "kinaema": "Kinaema", "chimera": "Chimera"}[m["kind"]]: m["checkpoint"]["sha256"]
        for m in results["models"]}
    text = (evals / "table1.md").read_text()
    test_shift, train_motion = text.split("## train-motion")
    assert "| LBHT |" in test_shift and "44.0 / 56.0 / 72.0 | 16.0 / 22.0 / 44.0 |" in test_shift
    assert "36.0 / 49.0 / 70.0" in test_shift  # Chimera's paper row
    assert "44.0 / 56.0 / 72.0" not in train_motion.split("## Checkpoints")[0]
    assert "Chimera − Kinaema at 2m/90°, T = 24" in test_shift


def test_a_folder_without_predictions_is_refused_naming_it(evals, tmp_path):
    (tmp_path / "results.json").write_text((evals / "runs/eval/results.json").read_text())
    result = subprocess.run([sys.executable, SCRIPTS / "table1.py", "--protocol", f"test-shift={tmp_path}"],
                            capture_output=True, text=True)
    assert result.returncode != 0
    assert f"{tmp_path}/predictions.h5 does not exist" in result.stderr


def test_teacher_json_holds_the_teachers_numbers_beside_the_prior(evals):
    """scripts/teacher_json.py (issue 28's docs/results/teacher.json): the teacher's accuracies,
    prior and queries per protocol and T are the user's own numpy numbers; one checkpoint sha256."""
    r = subprocess.run([sys.executable, SCRIPTS / "teacher_json.py", "--protocol", "test-shift=runs/eval",
                        "--protocol", "train-motion=runs/eval-train-motion", "--model", "LBHT", "--note", "tiny",
                        "--out", "teacher.json"], cwd=evals, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    summary = json.loads((evals / "teacher.json").read_text())
    assert set(summary["protocols"]) == {"test-shift", "train-motion"} and summary["note"] == "tiny"
    results = json.loads((evals / "runs" / "eval" / "results.json").read_text())
    (teacher,) = [m for m in results["models"] if m["kind"] == "teacher"]
    assert summary["checkpoint_sha256"] == teacher["checkpoint"]["sha256"]
    index = results["models"].index(teacher)
    for protocol, folder in (("test-shift", "eval"), ("train-motion", "eval-train-motion")):
        for seq_len in (24, 48):
            acc, queries, prior = own_numbers(evals / "runs" / folder / "predictions.h5", index, seq_len)
            cell = summary["protocols"][protocol][str(seq_len)]
            assert cell["queries"] == queries
            assert np.allclose(cell["model"], acc) and np.allclose(cell["prior"], prior), (protocol, seq_len)
    bad = subprocess.run([sys.executable, SCRIPTS / "teacher_json.py", "--protocol", "test-shift=runs/eval",
                          "--model", "Nobody"], cwd=evals, capture_output=True, text=True)
    assert bad.returncode != 0 and "names no model" in bad.stderr
