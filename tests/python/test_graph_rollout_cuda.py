"""On CUDA, train.graph_rollout=auto (each recurrent update as CUDA graphs on a bf16 copy of the
memory's weights) trains as the eager rollout does (graph_rollout=off: autocast on the fp32
masters). Kinaema, configs/tiny.yaml, 100 steps, same seed and batches, bf16 both ways. bf16 lets
the two drift apart, so the test compares averages. The mean logged loss over the last 50 steps
must agree within 5 %, and so must the final validation L_RPE. A weight copy that does not follow
the optimizer (docs/results/2026-12-22-kinaema-lr-h100) trains on its initial memory and fails
this. Skipped without a GPU."""
import json
import re
import shutil
import subprocess

import pytest

from conftest import CHIMERA_BIN, SOURCE_DIR, run_chimera

TINY = SOURCE_DIR / "configs" / "tiny.yaml"


def has_cuda():
    smi = shutil.which("nvidia-smi")
    return bool(smi) and subprocess.run([smi, "-L"], capture_output=True).returncode == 0


pytestmark = pytest.mark.skipif(not has_cuda(), reason="needs a CUDA GPU")


def distill(work, mode):
    result = subprocess.run(
        [CHIMERA_BIN, "distill", "--config", str(TINY), "--baseline", "train.device=cuda", "train.bf16=true",
         f"train.graph_rollout={mode}", "train.steps=100", "train.log_every=1", "optim.warmup_epochs=0.5",
         "validation.data=val.h5", "validation.every_steps=100", f"distill.out=runs/{mode}"],
        cwd=work, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    losses = [float(x) for x in re.findall(r"step \d+/\d+ loss (\S+)", result.stdout)]
    assert len(losses) == 100, result.stdout[-2000:]
    curve = [json.loads(line) for line in (work / "runs" / mode / "validation.jsonl").read_text().splitlines()]
    return losses, curve[-1]["rpe_loss"]


def test_graph_rollout_trains_as_the_eager_rollout(tmp_path):
    for split in ("train", "val"):  # the training split where the config has it, val.h5 beside it
        out = ["data.out=val.h5"] if split == "val" else []
        result = run_chimera("simulate", "--config", TINY, f"data.split={split}", *out, cwd=tmp_path)
        assert result.returncode == 0, result.stderr
    graph_losses, graph_val = distill(tmp_path, "auto")
    eager_losses, eager_val = distill(tmp_path, "off")
    graph_tail, eager_tail = sum(graph_losses[50:]) / 50, sum(eager_losses[50:]) / 50
    assert abs(graph_tail - eager_tail) <= 0.05 * eager_tail, (graph_tail, eager_tail)
    assert abs(graph_val - eager_val) <= 0.05 * eager_val, (graph_val, eager_val)
    # ...and the students did learn: the comparison is not between two untrained models.
    assert eager_tail < 0.9 * sum(eager_losses[:10]) / 10, eager_losses
