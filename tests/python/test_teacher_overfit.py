"""The whole teacher path learns (scripts/teacher_overfit.sh at the tiny size): simulator ->
loader -> LBHT -> L_RPE -> eval. Trained on 4 episodes and evaluated on those same episodes,
the teacher must be far above the predictors that ignore the observations (identity pose, the
best constant translation: scripts/prior_baseline.py) and its predictions must vary with the
query. A bug in the targets, the pose frames, the masks or the loss keeps it at that prior, as
a teacher trained far too briefly does (docs/results/2026-12-12-h100)."""
import os
import subprocess
import sys

from conftest import CHIMERA_BIN, SOURCE_DIR

sys.path.insert(0, str(SOURCE_DIR / "scripts"))
import prior_baseline  # noqa: E402


def test_teacher_memorises_a_few_episodes_far_above_the_prior(tmp_path):
    env = dict(os.environ, CHIMERA_BIN=str(CHIMERA_BIN), CONFIG=str(SOURCE_DIR / "configs" / "tiny.yaml"),
               EPISODES="4", LENGTH="32", STEPS="600", BATCH="4")
    r = subprocess.run(["bash", str(SOURCE_DIR / "scripts" / "teacher_overfit.sh"), str(tmp_path / "overfit")],
                       env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    (row,) = prior_baseline.baseline_rows(tmp_path / "overfit" / "eval" / "predictions.h5")
    assert row["queries"] >= 60
    model, identity, constant = row["model"], row["identity"], row["best_constant"]
    # (1 m, 10 deg), (1 m, 90 deg), (2 m, 90 deg): percentages.
    assert model[0] >= identity[0] + 30 and model[0] >= constant[0] + 30, row
    assert model[2] >= max(identity[2], constant[2]) + 25, row
    assert row["spread"] >= 0.3 * row["true_spread"], row
    assert (tmp_path / "overfit" / "summary.md").read_text().count("LBHT (teacher)") == 1
