"""Damaged or edited inputs are refused before they train anything, with one line that names the
file: an episode file whose bytes no longer match its manifest's sha256 (checked once per content:
FILE.verified), non-finite poses or odometry (file, dataset, episode, row), and a teacher-target
cache shard with a flipped byte (distill runs `cache verify` once per content)."""
import os
import shutil

import h5py
import numpy as np
import pytest

from conftest import SOURCE_DIR, run_chimera

TINY = SOURCE_DIR / "configs" / "tiny.yaml"


def ok(result):
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    return result


def refused(result, *fragments):
    assert result.returncode != 0, result.stdout[-2000:]
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def flip_a_byte(path):
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    root = tmp_path_factory.mktemp("damaged")
    ok(run_chimera("simulate", "--config", TINY, "data.split=train", cwd=root))
    ok(run_chimera("train-teacher", "--config", TINY, "train.steps=2", "train.out=runs/teacher", cwd=root))
    return root


def test_an_episode_file_is_hashed_once_and_refused_once_it_changed(work, tmp_path):
    train = work / "datasets/tiny/train.h5"
    stamp = work / "datasets/tiny/train.h5.verified"
    assert stamp.exists()  # the fixture's runs checked it
    before = stamp.stat().st_mtime_ns
    ok(run_chimera("train-teacher", "--config", TINY, "train.steps=1", "train.out=runs/again", cwd=work))
    assert stamp.stat().st_mtime_ns == before  # unchanged file: not hashed again

    shutil.copytree(work / "datasets", tmp_path / "datasets")
    copy = tmp_path / "datasets/tiny/train.h5"
    flip_a_byte(copy)
    refused(run_chimera("train-teacher", "--config", TINY, "train.steps=1", cwd=tmp_path),
            str(copy.relative_to(tmp_path)), "differs from the", "its manifest records", "simulate it again")
    refused(run_chimera("simulate", "--verify", copy, cwd=tmp_path), str(copy), "differs from the")
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("dataset", ["frames/pose", "frames/odometry"])
def test_non_finite_poses_or_odometry_name_file_dataset_episode_and_row(work, tmp_path, dataset):
    (tmp_path / "datasets/tiny").mkdir(parents=True)
    edited = tmp_path / "datasets/tiny/train.h5"  # no sidecar: an edited copy has no manifest to match
    shutil.copy(work / "datasets/tiny/train.h5", edited)
    with h5py.File(edited, "r+") as f:
        values = f[dataset][1]
        values[3, 0] = np.nan
        f[dataset][1] = values
    result = run_chimera("train-teacher", "--config", TINY, "train.steps=2", "data.loader_threads=1", cwd=tmp_path)
    refused(result, str(edited.relative_to(tmp_path)), f"{dataset} of episode 1 holds a non-finite value (row 3)")


def test_distillation_refuses_a_cache_shard_with_a_flipped_byte(work):
    ok(run_chimera("build-cache", "--config", TINY, "distill.teacher_checkpoint=runs/teacher",
                   "cache.out=runs/cache", cwd=work))
    common = ["--config", TINY, "train.steps=1", "distill.teacher_checkpoint=runs/teacher", "distill.cache=runs/cache"]
    ok(run_chimera("distill", *common, "distill.out=runs/student-ok", cwd=work))
    assert (work / "runs/cache/.verified").exists()
    shard = next((work / "runs/cache").glob("shard-*.h5"))
    flip_a_byte(shard)
    refused(run_chimera("distill", *common, "distill.out=runs/student-bad", cwd=work),
            "runs/cache: refused:", shard.name)
