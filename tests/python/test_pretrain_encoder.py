"""`chimera pretrain-encoder` end to end on configs/tiny.yaml with the real binary: it writes the
ViT as a DINOv2-named state dict that Python's torch.load reads and `model.encoder.weights`
loads into the teacher (checked in the teacher's exported checkpoint with h5py), its masked-image
loss goes down, a run stopped by SIGTERM and resumed ends exactly where the uninterrupted run
ends, and a bad setting is one line naming its key."""
import re
import signal
import subprocess

import h5py
import numpy as np
import pytest
import yaml

from conftest import CHIMERA_BIN, SOURCE_DIR, run_chimera

TINY = SOURCE_DIR / "configs" / "tiny.yaml"
torch = pytest.importorskip("torch")


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    root = tmp_path_factory.mktemp("pretrain")
    result = run_chimera("simulate", "--config", TINY, "data.split=train", cwd=root)
    assert result.returncode == 0, result.stderr
    return root


def pretrain(work, *overrides):
    result = run_chimera("pretrain-encoder", "--config", TINY, "train.bf16=false", *overrides, cwd=work)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    return result


def losses(stdout):
    return [float(x) for x in re.findall(r"\[pretrain\] step \d+/\d+ loss ([0-9.e+-]+)", stdout)]


def test_weights_are_dinov2_named_and_load_into_the_teacher(work):
    pretrain(work, "train.steps=4", "pretrain.out=runs/encoder")
    weights = torch.load(work / "runs/encoder/encoder.pt", weights_only=False)
    assert isinstance(weights, dict)
    for key in ("cls_token", "pos_embed", "mask_token", "patch_embed.proj.weight", "blocks.0.attn.qkv.weight",
                "blocks.0.ls1.gamma", "norm.weight"):
        assert key in weights, sorted(weights)
    assert not any(k.startswith("head") for k in weights), sorted(weights)  # the MIM head stays behind
    encoder = yaml.safe_load(TINY.read_text())["model"]["encoder"]
    patch = encoder.get("patch_size", 14)
    assert weights["patch_embed.proj.weight"].shape == (encoder["embed_dim"], 3, patch, patch)

    # A teacher started from them with the ViTs frozen keeps exactly these weights in both ViTs.
    r = run_chimera("train-teacher", "--config", TINY, "train.steps=2", "train.out=runs/teacher-pretrained",
                    "model.encoder.weights=runs/encoder/encoder.pt", "model.encoder.freeze=true", cwd=work)
    assert r.returncode == 0, r.stderr[-2000:]
    r = run_chimera("checkpoint", "export", "runs/teacher-pretrained", "teacher.h5", cwd=work)
    assert r.returncode == 0, r.stderr
    with h5py.File(work / "teacher.h5") as f:
        names = []
        f.visititems(lambda name, obj: names.append(name) if isinstance(obj, h5py.Dataset) else None)
        for prefix in ("obs_encoder.vit.", "decoder.goal_encoder."):
            for key in ("blocks.0.attn.qkv.weight", "pos_embed", "patch_embed.proj.weight"):
                [name] = [n for n in names if n.endswith(prefix + key)]
                assert np.array_equal(f[name][()], weights[key].numpy()), name


def test_masked_image_loss_goes_down(work):
    result = pretrain(work, "train.steps=60", "train.log_every=5", "optim.lr=3e-3", "optim.warmup_epochs=0",
                      "pretrain.out=runs/encoder-loss")
    values = losses(result.stdout)
    assert len(values) >= 10, result.stdout[-2000:]
    assert np.mean(values[-3:]) < 0.8 * np.mean(values[:3]), values


def test_stopped_and_resumed_run_equals_uninterrupted(work):
    common = ["train.steps=150", "checkpoint.every_steps=4", "checkpoint.keep=2", "train.bf16=false"]
    pretrain(work, *common, "pretrain.out=runs/full")
    process = subprocess.Popen([CHIMERA_BIN, "pretrain-encoder", "--config", str(TINY), *common,
                                "pretrain.out=runs/cut", "train.log_every=1"],
                               cwd=work, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        for line in process.stdout:
            if re.search(r"step (9|1\d)/150", line):  # past at least two checkpoints
                break
        process.send_signal(signal.SIGTERM)
        rest, _ = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 75, rest  # checkpointed: the requeue code
    assert not (work / "runs/cut/encoder.pt").exists()  # the weights are written when the run finishes
    resumed = pretrain(work, *common, "pretrain.out=runs/cut", "checkpoint.resume=auto")
    assert "resumed from" in resumed.stdout
    full = torch.load(work / "runs/full/encoder.pt", weights_only=False)
    cut = torch.load(work / "runs/cut/encoder.pt", weights_only=False)
    assert full.keys() == cut.keys()
    for key in full:
        assert torch.equal(full[key], cut[key]), key


def test_bad_mask_ratio_is_one_line_naming_the_key(work):
    r = run_chimera("pretrain-encoder", "--config", TINY, "pretrain.mask_ratio=1.5", cwd=work)
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "pretrain.mask_ratio" in lines[0], r.stderr
