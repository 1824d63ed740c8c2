"""A full disk during a write (a small tmpfs) is an error with one line naming the file and exit 1,
and leaves no temporary file behind, for `simulate`, `build-cache` and `eval` — never a crash
(HDF5's at-exit close used to meet the objects the failed write could not close: SIGSEGV)."""
import os
import subprocess

import pytest

from conftest import CHIMERA_BIN, SOURCE_DIR, run_chimera

TINY = SOURCE_DIR / "configs" / "tiny.yaml"


@pytest.fixture
def small_disk(tmp_path):
    """A mount factory: small_disk(size) -> an empty folder on a tmpfs of that size (skips without mount rights)."""
    mounts = []

    def mount(size):
        where = tmp_path / f"disk-{len(mounts)}"
        where.mkdir()
        result = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                                capture_output=True, text=True)
        if result.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here: {result.stderr.strip()}")
        mounts.append(where)
        return where

    yield mount
    for where in mounts:
        subprocess.run(["umount", str(where)], capture_output=True)


def assert_clean_failure(result, folder):
    assert result.returncode == 1, (result.returncode, result.stdout[-2000:], result.stderr[-2000:])
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("chimera: error: ") and str(folder) in lines[0], result.stderr
    assert not [p for p in folder.rglob("*") if p.name.endswith(".tmp")], list(folder.rglob("*"))


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    root = tmp_path_factory.mktemp("full-disk")
    for split in ("train", "test"):
        assert run_chimera("simulate", "--config", TINY, f"data.split={split}", cwd=root).returncode == 0
    assert run_chimera("train-teacher", "--config", TINY, "train.steps=2", "train.out=runs/teacher",
                       cwd=root).returncode == 0
    return root


def test_simulate(small_disk, tmp_path):
    disk = small_disk("1m")
    result = run_chimera("simulate", "--config", TINY, "data.split=train", "data.episodes=16",
                         f"data.out={disk}/train.h5", cwd=tmp_path)
    assert_clean_failure(result, disk)
    assert not (disk / "train.h5").exists()


def test_build_cache(small_disk, work):
    disk = small_disk("48k")
    result = run_chimera("build-cache", "--config", TINY, "distill.teacher_checkpoint=runs/teacher",
                         f"cache.out={disk}/cache", cwd=work)
    assert_clean_failure(result, disk)
    assert not (disk / "cache" / "manifest.yaml").exists()


def test_eval(small_disk, work):
    disk = small_disk("64k")
    result = run_chimera("eval", "--config", TINY, "eval.checkpoints=[runs/teacher]", "eval.save_predictions=true",
                         f"eval.out={disk}/eval", cwd=work)
    assert_clean_failure(result, disk)
