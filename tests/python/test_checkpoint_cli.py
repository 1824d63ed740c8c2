"""`chimera checkpoint info|diff|export` end to end: exit codes, messages, and
the HDF5 export read back with h5py.

The checkpoints are real ones, written by the checkpoint library itself: the
GoogleTest binary's CheckpointCliFixtures.Write test (with
CHIMERA_CKPT_FIXTURE_DIR set) saves
  run-a: TinyNet(hidden=4) after one Adam step, steps 5 and 10, fc.weight[1][2] = 0.5
  run-b: the same, fc.weight[1][2] = 0.75 (a perturbation of exactly 0.25)
  run-c: TinyNet(hidden=5), another architecture.
Env: CHIMERA_BIN (the chimera binary); CHIMERA_CHECKPOINTS_TESTS (the gtest
binary; default: <dir of CHIMERA_BIN>/tests/chimera_checkpoints_tests).
"""
import hashlib
import json
import os
import shutil
import subprocess
from pathlib import Path

import h5py
import numpy as np
import pytest

BIN = os.environ.get("CHIMERA_BIN", "build/chimera")


def gtest_binary():
    path = os.environ.get("CHIMERA_CHECKPOINTS_TESTS") or str(
        Path(BIN).resolve().parent / "tests" / "chimera_checkpoints_tests")
    assert os.path.exists(path), f"checkpoint test binary not found at {path} (build chimera_checkpoints_tests)"
    return path


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("ckpt")
    env = dict(os.environ, CHIMERA_CKPT_FIXTURE_DIR=str(root))
    proc = subprocess.run([gtest_binary(), "--gtest_filter=CheckpointCliFixtures.Write"], env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (root / "run-a" / "checkpoints" / "latest").exists()
    return root


def ckpt(root, run, step=10):
    return root / run / "checkpoints" / f"step-{step:06d}"


def chimera(*args):
    return subprocess.run([BIN, "checkpoint", *map(str, args)], capture_output=True, text=True, timeout=120)


def test_info_text(runs):
    p = chimera("info", ckpt(runs, "run-a"))
    assert p.returncode == 0, p.stderr
    assert "valid: yes" in p.stdout
    assert "step: 10" in p.stdout and "epoch: 1" in p.stdout
    assert "parameters: 26" in p.stdout  # 3*4 + 4 + 4*2 + 2
    assert "train.batch_size: 8" in p.stdout


def test_info_json_and_run_folder_resolves_latest(runs):
    p = chimera("info", "--json", runs / "run-a")
    assert p.returncode == 0, p.stderr
    info = json.loads(p.stdout)
    assert info["valid"] is True
    assert info["step"] == 10 and info["epoch"] == 1 and info["world_size"] == 1
    assert info["parameters"] == 26
    assert info["modules"] == [{"name": "net", "parameters": 26, "tensors": 5}]
    assert "steps: 100" in info["config"]
    assert {f["name"] for f in info["files"]} == {"model-net.pt", "optim-net.pt", "extra.pt", "rank-00000.pt"}


@pytest.mark.parametrize("damage,needle", [
    ("flip", "model-net.pt: sha256 mismatch"),
    ("truncate", "model-net.pt: truncated"),
    ("remove", "model-net.pt: missing file"),
])
def test_info_refuses_damaged_checkpoint(runs, tmp_path, damage, needle):
    bad = tmp_path / "step-000010"
    shutil.copytree(ckpt(runs, "run-a"), bad)
    target = bad / "model-net.pt"
    data = bytearray(target.read_bytes())
    if damage == "flip":
        data[len(data) // 2] ^= 0xFF
        target.write_bytes(bytes(data))
    elif damage == "truncate":
        target.write_bytes(bytes(data[: len(data) // 3]))
    else:
        target.unlink()
    p = chimera("info", bad)
    assert p.returncode == 2, p.stdout + p.stderr
    assert needle in p.stderr
    p = chimera("info", "--json", bad)
    assert p.returncode == 2
    assert json.loads(p.stdout)["valid"] is False
    # diff and export refuse it too.
    assert chimera("diff", bad, ckpt(runs, "run-a")).returncode == 2
    assert chimera("export", bad, tmp_path / "x.h5").returncode == 2


def test_info_missing_path_exits_2(runs, tmp_path):
    p = chimera("info", tmp_path / "does-not-exist")
    assert p.returncode == 2
    assert "does-not-exist" in p.stderr


def test_diff_identical_is_zero(runs):
    p = chimera("diff", ckpt(runs, "run-a"), ckpt(runs, "run-a"))
    assert p.returncode == 0, p.stderr
    assert float(p.stdout.strip().split()[-1]) == 0.0


def test_diff_perturbed_is_the_perturbation(runs):
    p = chimera("diff", "--per-tensor", ckpt(runs, "run-a"), ckpt(runs, "run-b"))
    assert p.returncode == 0, p.stderr
    lines = p.stdout.strip().splitlines()
    assert lines[-1] == "max_abs_diff: 0.25"
    per = {line.split()[0]: float(line.split()[-1]) for line in lines[:-1]}
    assert per == {"net/fc.weight": 0.25, "net/fc.bias": 0.0, "net/head.0.weight": 0.0,
                   "net/head.0.bias": 0.0, "net/count": 0.0}


def test_diff_other_architecture_exits_2_naming_the_tensor(runs):
    p = chimera("diff", ckpt(runs, "run-a"), ckpt(runs, "run-c"))
    assert p.returncode == 2
    assert "net/fc.weight" in p.stderr and "[4, 3]" in p.stderr and "[5, 3]" in p.stderr


def test_export_is_readable_with_h5py(runs, tmp_path):
    out_a, out_b = tmp_path / "a.h5", tmp_path / "b.h5"
    for src, out in ((ckpt(runs, "run-a"), out_a), (ckpt(runs, "run-b"), out_b)):
        p = chimera("export", src, out)
        assert p.returncode == 0, p.stderr
    with h5py.File(out_a, "r") as a, h5py.File(out_b, "r") as b:
        assert int(a.attrs["step"]) == 10 and int(a.attrs["epoch"]) == 1
        # Provenance, strings as the episode files store them (variable-length UTF-8: h5py gives str).
        manifest = ckpt(runs, "run-a") / "manifest.yaml"
        assert a.attrs["checkpoint_sha256"] == hashlib.sha256(manifest.read_bytes()).hexdigest()
        assert isinstance(a.attrs["chimera_version"], str) and a.attrs["chimera_version"]
        assert isinstance(a.attrs["config"], str)
        assert sorted(a["net"].keys()) == ["count", "fc.bias", "fc.weight", "head.0.bias", "head.0.weight"]
        assert a["net/fc.weight"].shape == (4, 3) and a["net/fc.weight"].dtype == np.float32
        assert a["net/head.0.weight"].shape == (2, 4)
        assert a["net/count"].dtype == np.int64 and int(a["net/count"][0]) == 1
        assert int(a["net/count"].attrs["buffer"]) == 1 and int(a["net/fc.weight"].attrs["buffer"]) == 0
        assert a["net/fc.weight"][1, 2] == np.float32(0.5)
        delta = b["net/fc.weight"][()] - a["net/fc.weight"][()]
        expected = np.zeros((4, 3), np.float32)
        expected[1, 2] = 0.25
        np.testing.assert_array_equal(delta, expected)
        np.testing.assert_array_equal(a["net/fc.bias"][()], b["net/fc.bias"][()])
