"""The output side of `chimera eval` from Python (issue 8).

Two honest checks without a trained model:
  * plot_report.py renders the five PNGs (right pixel size, non-empty) from a
    results.json built here by hand in the documented layout
    (trainer/eval/results_json.cpp), and tolerates models without some analyses;
  * predictions.h5 round-trips through h5py: the C++ writer is run by the
    GoogleTest case EvalReport.PredictionsFileForPython, which writes the file to
    $CHIMERA_PREDICTIONS_OUT when that is set; its rows follow expected_row()
    below (same formula as prediction_value() in tests/trainer/eval_report_test.cpp).
    The test binary is $CHIMERA_TRAINER_TESTS, else <dir of $CHIMERA_BIN>/tests/chimera_trainer_tests.
The predictions.h5 of a real `chimera eval` run is read in
tests/python/test_training.py (test_eval_predictions_h5_matches_results_json).
"""
import json
import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import CHIMERA_BIN, SOURCE_DIR

PLOT_SCRIPT = SOURCE_DIR / "trainer" / "eval" / "plot_report.py"
FIGURES = [
    "fig1_accuracy_vs_query_age.png",
    "fig2_accuracy_vs_encoded_length.png",
    "fig3_accuracy_matrix.png",
    "fig4_memory_stability.png",
    "fig5_token_change_histogram.png",
]
LINE_SIZE = (1000, 600)

sys.path.insert(0, str(PLOT_SCRIPT.parent))
import plot_report  # noqa: E402


def png_size(path):
    data = Path(path).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def acc(within, total):
    return {"within": list(within), "total": total,
            "percent": [100.0 * w / total if total else 0.0 for w in within]}


def model(name, kind, skill, with_stability=True):
    """A plausible model: accuracy falls with query age and encoded length."""
    edges = list(range(0, 801, 80))
    bins = [acc((int(skill * 10 * (i + 1) / 10), int(skill * 20), int(skill * 30 * (0.5 + i / 20))), 40)
            for i in range(10)]
    steps = [50, 100, 200, 400, 800]
    enc = [acc((int(skill * 30), int(skill * 40), int(skill * 60 - 5 * i)), 100) for i in range(5)]
    mem_steps = [200, 400, 600, 800]
    q_edges = list(range(0, 801, 200))
    cells = [[acc((10, 20, int(skill * 40)), 50) if (j + 1) * 200 <= t else acc((0, 0, 0), 0)
              for j in range(4)] for t in mem_steps]
    rng = np.random.default_rng(sum(map(ord, name)))
    stability = {"steps": [], "normalized_update_norm": [], "episodes": 0, "tokens": 0,
                 "token_change_edges": [], "token_change_counts": [], "token_change_episodes": 0}
    if with_stability:
        stability = {"steps": list(range(1, 801)),
                     "normalized_update_norm": list(0.1 + 0.02 * rng.random(800)),
                     "episodes": 8, "tokens": 20,
                     "token_change_edges": [k * 0.005 for k in range(41)],
                     "token_change_counts": [int(c) for c in rng.integers(0, 10, 40)],
                     "token_change_episodes": 8}
    return {"name": name, "kind": kind, "checkpoint": {"path": f"/runs/{kind}.ckpt", "sha256": "ab" * 32},
            "memory_values": 61440,
            "table": [{"seq_len": 200, "accuracy": acc((36, 49, 70), 100)},
                      {"seq_len": 800, "accuracy": acc((18, 25, 45), 100)}],
            "query_age": {"memory_step": 800, "query_step_edges": edges, "bins": bins},
            "encoded_length": {"steps": steps, "accuracy": enc},
            "matrix": {"memory_steps": mem_steps, "query_step_edges": q_edges, "cells": cells},
            "stability": stability}


def results(models):
    return {"schema": "chimera.eval_results", "version": 1, "chimera_version": "test",
            "created_utc": "2025-01-01T00:00:00Z",
            "thresholds": [{"name": "1m_10deg", "metres": 1.0, "degrees": 10.0},
                           {"name": "1m_90deg", "metres": 1.0, "degrees": 90.0},
                           {"name": "2m_90deg", "metres": 2.0, "degrees": 90.0}],
            "settings": {"split": "val", "data_path": "", "seq_lens": [200, 800], "query_kind": "alternative",
                         "episodes": 8, "world_size": 1, "seed": 0, "resolved_config": ""},
            "models": models}


def run_plot(tmp_path, res):
    path = tmp_path / "results.json"
    path.write_text(json.dumps(res))
    out = tmp_path / "figures"
    proc = subprocess.run([sys.executable, str(PLOT_SCRIPT), str(path), str(out)], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    return out


def check_figures(out, n_models, difference=False):
    for name in FIGURES:
        f = out / name
        assert f.is_file() and f.stat().st_size > 1000, f"{f} missing or tiny"
        expected = plot_report.matrix_size(n_models, difference) if name.startswith("fig3") else LINE_SIZE
        assert png_size(f) == expected, name


def test_plot_report_renders_five_figures(tmp_path):
    teacher = model("LBHT (teacher)", "teacher", 1.0)
    # As `chimera eval` gives it: N_t at the memory grid only (bottleneck per prefix), no histogram.
    teacher["stability"].update(sampling="prefixes", steps=list(range(100, 801, 100)),
                                normalized_update_norm=[0.05 + 0.001 * k for k in range(8)],
                                token_change_edges=[], token_change_counts=[], token_change_episodes=0)
    res = results([teacher, model("Kinaema", "kinaema", 0.7), model("Chimera", "chimera", 0.9)])
    check_figures(run_plot(tmp_path, res), 3, difference=True)  # Chimera − Kinaema: a fourth panel


def test_plot_report_draws_points_at_zero_and_hundred_percent(tmp_path):
    """A bin where every query (or none) is answered: its interval touches the axis end, no error."""
    m = model("Chimera", "chimera", 0.9)
    m["query_age"]["bins"][0] = acc((7, 7, 7), 7)
    m["query_age"]["bins"][1] = acc((0, 0, 0), 5)
    m["encoded_length"]["accuracy"][0] = acc((3, 3, 3), 3)
    check_figures(run_plot(tmp_path, results([m])), 1)


def test_plot_report_without_optional_analyses(tmp_path):
    # The teacher without N_t / token change, and a model with nothing but the table.
    bare = model("Bare", "chimera", 0.5, with_stability=False)
    bare["query_age"] = {"memory_step": 0, "query_step_edges": [], "bins": []}
    bare["encoded_length"] = {"steps": [], "accuracy": []}
    bare["matrix"] = {"memory_steps": [], "query_step_edges": [], "cells": []}
    res = results([model("LBHT", "teacher", 1.0, with_stability=False), bare])
    check_figures(run_plot(tmp_path, res), 1)  # only the teacher has a matrix panel


def test_plot_report_rejects_other_files(tmp_path):
    path = tmp_path / "results.json"
    path.write_text(json.dumps({"schema": "something else"}))
    proc = subprocess.run([sys.executable, str(PLOT_SCRIPT), str(path), str(tmp_path)], capture_output=True,
                          text=True)
    assert proc.returncode == 1 and "chimera.eval_results" in proc.stderr


# ---- predictions.h5 ------------------------------------------------------------------

N_ROWS = 37  # rows the GoogleTest case writes (in three batches: 20 from model 0, then 10 and 7 from model 1)
MODEL_NAMES = ["Chimera", "Kinaema baseline"]


def expected_row(i):
    """Row i as written by EvalReport.PredictionsFileForPython (prediction_value() in the C++ test)."""
    model = 0 if i < 20 else 1
    pred = [0.5 * i + 0.25 * k for k in range(12)]
    true = [0.125 * i - 0.5 * k for k in range(12)]
    return {"model": model, "episode": i // 4, "seq_len": 100 * (i % 2 + 1), "memory_step": 10 * (i % 5 + 1), "query_step": i % 7 + 1,
            "pred_translation": pred[:3], "pred_rotation": pred[3:], "true_translation": true[:3],
            "true_rotation": true[3:], "translation_error_m": 0.01 * i, "rotation_error_deg": 1.5 * i}


def trainer_tests_binary():
    env = os.environ.get("CHIMERA_TRAINER_TESTS")
    path = Path(env) if env else Path(CHIMERA_BIN).parent / "tests" / "chimera_trainer_tests"
    assert path.is_file(), f"{path} not found: build chimera_trainer_tests or set CHIMERA_TRAINER_TESTS"
    return path


def test_predictions_h5_round_trips_through_h5py(tmp_path):
    h5py = pytest.importorskip("h5py")
    out = tmp_path / "predictions.h5"
    proc = subprocess.run([str(trainer_tests_binary()), "--gtest_filter=EvalReport.PredictionsFileForPython"],
                          env={**os.environ, "CHIMERA_PREDICTIONS_OUT": str(out)}, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "[  PASSED  ] 1 test" in proc.stdout, proc.stdout
    with h5py.File(out, "r") as f:
        assert f.attrs["schema"] in ("chimera.predictions", b"chimera.predictions")
        assert int(f.attrs["version"]) == 1
        assert list(f["model_names"].asstr()[:]) == MODEL_NAMES
        shapes = {"model": (N_ROWS,), "episode": (N_ROWS,), "seq_len": (N_ROWS,), "memory_step": (N_ROWS,), "query_step": (N_ROWS,),
                  "pred_translation": (N_ROWS, 3), "pred_rotation": (N_ROWS, 9), "true_translation": (N_ROWS, 3),
                  "true_rotation": (N_ROWS, 9), "translation_error_m": (N_ROWS,), "rotation_error_deg": (N_ROWS,)}
        for name, shape in shapes.items():
            assert f[name].shape == shape, name
            assert f[name].chunks is not None, f"{name} should be chunked (appendable)"
        assert f["episode"].dtype == np.int64 and f["model"].dtype == np.int32
        assert f["pred_rotation"].dtype == np.float32
        data = {name: f[name][:] for name in shapes}
    for i in range(N_ROWS):
        row = expected_row(i)
        for name, value in row.items():
            np.testing.assert_allclose(data[name][i], np.asarray(value, dtype=np.float32), rtol=1e-6,
                                       err_msg=f"row {i} {name}")
    # The typical analysis: per-model mean error by model name.
    names = f_names = np.array(MODEL_NAMES)[data["model"]]
    assert (f_names == "Kinaema baseline").sum() == 17 and names[0] == "Chimera"


def test_wilson_intervals_by_hand():
    lo, hi = plot_report.wilson_interval(5, 10)
    assert abs(lo - 23.66) < 0.01 and abs(hi - 76.34) < 0.01
    lo, hi = plot_report.wilson_interval(0, 4)  # no hit in 4 queries: still up to 49 %
    assert abs(lo) < 1e-9 and abs(hi - 48.99) < 0.01
    assert plot_report.wilson_interval(0, 0) is None
    lo, hi = plot_report.wilson_interval(7, 7)  # all hits: the interval ends at 100 % (up to rounding)
    assert abs(hi - 100.0) < 1e-9 and lo < 100.0
    wide, narrow = plot_report.wilson_interval(20, 40), plot_report.wilson_interval(500, 1000)
    assert wide[1] - wide[0] > 4 * (narrow[1] - narrow[0])  # few queries, a wide interval


def test_difference_panel_is_chimera_minus_kinaema_cell_by_cell():
    chimera, kinaema = model("Chimera", "chimera", 0.9), model("Kinaema", "kinaema", 0.7)
    teacher = model("LBHT", "teacher", 1.0)
    assert plot_report.difference_pair([teacher, kinaema, chimera]) == (chimera, kinaema)
    grid = plot_report.difference_grid(chimera, kinaema, 2)
    # cells hold 2m/90° hits int(skill * 40) of 50: 36/50 - 28/50 = 16 points; no queries: None
    assert grid[3] == [16.0, 16.0, 16.0, 16.0] and grid[0] == [16.0, None, None, None]
    other_grid = model("Kinaema", "kinaema", 0.7)
    other_grid["matrix"]["memory_steps"] = [100, 200, 300, 400]
    assert plot_report.difference_pair([chimera, other_grid]) is None  # different grids: no panel
    assert plot_report.difference_pair([teacher, chimera]) is None


def test_token_histogram_axis_ends_at_the_last_filled_bin():
    a, b = model("A", "chimera", 0.9), model("B", "kinaema", 0.7)
    a["stability"]["token_change_counts"] = [0] * 40
    a["stability"]["token_change_counts"][3] = 5
    b["stability"]["token_change_counts"] = [0] * 40
    b["stability"]["token_change_counts"][7] = 2
    assert plot_report.token_hist_xmax([a, b]) == b["stability"]["token_change_edges"][8]
