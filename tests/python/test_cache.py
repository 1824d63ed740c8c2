"""The teacher-target cache end to end on configs/tiny.yaml with the real binary:
cached distillation equals live distillation; a build killed with SIGKILL and
rerun resumes without recomputing committed chunks and ends byte-identical to an
uninterrupted build; 2 ranks under a real mpirun write shards whose union is the
1-rank cache; `chimera cache verify` names a flipped byte, a truncated and a
missing shard; distillation refuses a cache of another teacher, data set, plan
or shape; h5py reads the shards; the float16 cache is within its documented bound."""
import json
import os
import re
import shutil
import signal
import subprocess
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from conftest import CHIMERA_BIN, SOURCE_DIR, run_chimera

TINY = SOURCE_DIR / "configs" / "tiny.yaml"
MPIRUN = shutil.which("mpirun")
MPI_FLAGS = ["--oversubscribe", "--allow-run-as-root", "--mca", "btl", "self,vader,tcp",
             "--mca", "btl_vader_single_copy_mechanism", "none"]
EQUIVALENCE = ["optim.eps=1e-6", "train.bf16=false"]  # see test_training.py
SHARD1 = "shard-00000-of-00001.h5"


def chimera(work, *args, ok=True, env=None, ranks=1):
    command = [CHIMERA_BIN, *map(str, args)]
    if ranks > 1:
        command = [MPIRUN, *MPI_FLAGS, "-np", str(ranks), *command]
    result = subprocess.run(command, cwd=work, capture_output=True, text=True, timeout=600,
                            env=dict(os.environ, **(env or {})))
    if ok:
        assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """Tiny train split, a 4-step teacher, and its float32 cache (runs/cache)."""
    root = tmp_path_factory.mktemp("cache")
    chimera(root, "simulate", "--config", TINY, "data.split=train")
    chimera(root, "train-teacher", "--config", TINY, "train.steps=4", "train.out=runs/teacher")
    chimera(root, "build-cache", "--config", TINY, "distill.teacher_checkpoint=runs/teacher",
            "cache.out=runs/cache")
    return root


def build(work, out, *extra, **kw):
    return chimera(work, "build-cache", "--config", TINY, "distill.teacher_checkpoint=runs/teacher",
                   f"cache.out={out}", *extra, **kw)


def targets_by_key(paths):
    """{(episode, end): target} over the shards."""
    out = {}
    for path in paths:
        with h5py.File(path, "r") as f:
            for (episode, end), target in zip(f["index"][()], f["targets"][()]):
                assert (int(episode), int(end)) not in out
                out[(int(episode), int(end))] = target
    return out


def max_abs_diff(work, a, b):
    result = chimera(work, "checkpoint", "diff", a, b)
    return float(re.search(r"max_abs_diff: (\S+)", result.stdout).group(1))


def test_cached_distillation_equals_live_distillation(work):
    common = ["--config", TINY, "train.steps=3", "distill.teacher_checkpoint=runs/teacher", *EQUIVALENCE]
    chimera(work, "distill", *common, "distill.teacher=live", "distill.out=runs/d-live")
    cached = chimera(work, "distill", *common, "distill.teacher=cache", "distill.cache=runs/cache",
                     "distill.out=runs/d-cache")
    assert max_abs_diff(work, "runs/d-live", "runs/d-cache") <= 1e-5
    # 3 steps x batch 4 x 4 segment ends, all from the cache, read ahead by the prefetcher.
    summary = re.search(r"cache: (\d+) targets read \(hits (\d+), misses (\d+)\).*?(\d+) batches prefetched",
                        cached.stdout)
    assert summary, cached.stdout
    assert summary.groups() == ("48", "48", "0", "3")
    # ...and the student did learn from the targets (lambda > 0 changes it).
    chimera(work, "distill", "--config", TINY, "train.steps=3", "--baseline", *EQUIVALENCE, "distill.out=runs/d-base")
    assert max_abs_diff(work, "runs/d-base", "runs/d-cache") > 0


def test_h5py_reads_the_shards_and_the_manifest_lists_them(work):
    manifest = (work / "runs/cache/manifest.yaml").read_text()
    assert "format: chimera-teacher-cache" in manifest and "dtype: float32" in manifest
    assert "stride: 2" in manifest and "segments: 4" in manifest
    with h5py.File(work / "runs/cache" / SHARD1, "r") as f:
        targets, index, episodes = f["targets"], f["index"][()], f["episodes"][()]
        # 8 episodes of >= 24 frames, plan min 8 max 24 N 4 stride 2 (T = 8, 10, ..., 24 in segments
        # as equal as the stride allows): ends 2, 4, ..., 24 each, 12 per episode.
        assert targets.shape == (96, 4, 64) and targets.dtype == np.float32
        assert targets.chunks == (1, 4, 64)
        assert targets.attrs["chimera_dtype"] == "float32"
        assert index.shape == (96, 2)
        assert [tuple(r) for r in index[:12]] == [(0, e) for e in range(2, 25, 2)]
        assert sorted(map(tuple, index)) == [tuple(r) for r in index]
        assert episodes[:, 0].tolist() == list(range(8)) and (episodes[:, 1] >= 24).all()
        assert np.isfinite(targets[()]).all()
    assert re.search(r"sha256: [0-9a-f]{64}", manifest)


def test_killed_build_resumes_without_recomputing_and_ends_identical(work):
    out = work / "runs/cache-kill"
    command = [CHIMERA_BIN, "build-cache", "--config", str(TINY), "distill.teacher_checkpoint=runs/teacher",
               f"cache.out={out}", "cache.commit_episodes=1"]
    proc = subprocess.Popen(command, cwd=work, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env=dict(os.environ, CHIMERA_CACHE_TEST_CHUNK_DELAY_S="0.4"))
    chunks = out / ".build" / "rank-00000"
    deadline = time.time() + 60
    while time.time() < deadline and len(list(chunks.glob("chunk-*.bin"))) < 3:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    committed = sorted(chunks.glob("chunk-*.bin"))
    assert 3 <= len(committed) < 8, committed
    assert not (out / "manifest.yaml").exists() and not (out / SHARD1).exists()
    stamps = {p.name: p.stat().st_mtime_ns for p in committed}

    # A resume with other settings is refused (it would mix two caches).
    refused = build(work, out, "cache.commit_episodes=1", "cache.dtype=float16", ok=False)
    assert refused.returncode == 2 and "unfinished build" in refused.stderr, refused.stderr
    assert {p.name: p.stat().st_mtime_ns for p in committed if p.exists()} == stamps

    resumed = build(work, out, "cache.commit_episodes=1")
    k = len(committed)
    # 12 targets per episode (test_h5py_reads_the_shards_and_the_manifest_lists_them)
    assert f"{k} of 8 chunks ({12 * k} targets) already committed, not recomputed" in resumed.stdout, resumed.stdout
    assert f"{12 * (8 - k)} computed now" in resumed.stdout, resumed.stdout
    assert (out / SHARD1).read_bytes() == (work / "runs/cache" / SHARD1).read_bytes()
    assert not (out / ".build").exists()
    # Running it again is a no-op.
    again = build(work, out, "cache.commit_episodes=1")
    assert "is complete" in again.stdout


@pytest.mark.skipif(MPIRUN is None, reason="mpirun not installed")
def test_an_error_on_one_rank_ends_the_whole_build_at_once_naming_the_rank(work):
    """Rank 1 alone cannot make its build folder (a file sits where it goes): its one-line error
    aborts the job with its exit code while rank 0 computes on, instead of rank 0 waiting in the
    shard all-gather until distributed.timeout_s and rank 1 in MPI_Finalize."""
    out = work / "runs/cache-one-rank-fails"
    (out / ".build").mkdir(parents=True)
    (out / ".build" / "rank-00001").write_text("in the way")
    start = time.time()
    r = build(work, out, "distributed.timeout_s=120", ok=False, ranks=2)
    elapsed = time.time() - start
    output = r.stdout + r.stderr
    assert r.returncode == 1, output[-3000:]
    assert elapsed < 30, output[-3000:]
    assert re.search(r"chimera: rank 1 \(host [^)]*\): error: .*rank-00001", output), output[-3000:]
    assert not (out / "manifest.yaml").exists()  # not a cache: `cache verify` and distill refuse it


@pytest.mark.parametrize("ranks", [1, 2])
def test_max_minutes_stops_at_a_chunk_with_the_requeue_code_and_the_rerun_completes(work, ranks):
    """train.max_minutes (which the sbatch wrapper passes) ends the build at a chunk boundary with
    exit 75 on every rank, none left waiting in the merge; the rerun ends with the uninterrupted cache."""
    if ranks > 1 and MPIRUN is None:
        pytest.skip("mpirun not installed")
    out = work / f"runs/cache-max-minutes-{ranks}"
    stopped = build(work, out, "cache.commit_episodes=1", "train.max_minutes=0.0001", ok=False, ranks=ranks)
    assert stopped.returncode == 75, stopped.stdout[-3000:] + stopped.stderr[-3000:]
    assert "stopped after committing chunk 0; run again to resume" in stopped.stdout, stopped.stdout
    assert not (out / "manifest.yaml").exists()
    resumed = build(work, out, "cache.commit_episodes=1", ranks=ranks)
    assert "already committed, not recomputed" in resumed.stdout, resumed.stdout
    shards = sorted(out.glob("shard-*.h5"))
    assert len(shards) == ranks
    single = targets_by_key([work / "runs/cache" / SHARD1])
    union = targets_by_key(shards)
    assert union.keys() == single.keys()
    assert max(float(np.abs(union[k] - single[k]).max()) for k in single) == 0.0


def test_a_second_build_into_the_same_folder_is_refused_naming_the_first(work):
    out = work / "runs/cache-locked"
    proc = subprocess.Popen([CHIMERA_BIN, "build-cache", "--config", str(TINY), "distill.teacher_checkpoint=runs/teacher",
                             f"cache.out={out}", "cache.commit_episodes=1"], cwd=work,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env=dict(os.environ, CHIMERA_CACHE_TEST_CHUNK_DELAY_S="0.5"))
    try:
        deadline = time.time() + 60
        while time.time() < deadline and not list((out / ".build").glob("rank-*/chunk-*.bin")):
            time.sleep(0.05)
        second = build(work, out, "cache.commit_episodes=1", ok=False)
        assert second.returncode != 0
        assert f"cache.out: {out} is in use by pid {proc.pid} on " in second.stderr, second.stderr
        assert len(second.stderr.strip().splitlines()) == 1, second.stderr
    finally:
        proc.kill()
        proc.wait(timeout=30)
    # The lock went with its holder: the next build takes the folder over and completes it.
    build(work, out, "cache.commit_episodes=1")
    assert (out / SHARD1).read_bytes() == (work / "runs/cache" / SHARD1).read_bytes()


def test_two_ranks_write_shards_whose_union_is_the_one_rank_cache(work):
    out = work / "runs/cache-2"
    build(work, out, ranks=2)
    shards = sorted(out.glob("shard-*.h5"))
    assert [p.name for p in shards] == ["shard-00000-of-00002.h5", "shard-00001-of-00002.h5"]
    with h5py.File(shards[1], "r") as f:
        assert set(f["episodes"][:, 0].tolist()) == {1, 3, 5, 7}
    union, single = targets_by_key(shards), targets_by_key([work / "runs/cache" / SHARD1])
    assert union.keys() == single.keys()
    assert max(float(np.abs(union[k] - single[k]).max()) for k in single) == 0.0
    assert chimera(work, "cache", "verify", out).returncode == 0


def test_cache_verify_names_a_flipped_byte_a_truncated_and_a_missing_shard(work):
    ok = chimera(work, "cache", "verify", "runs/cache")
    assert ok.stdout.startswith("ok: runs/cache: 1 shard(s), 8 episodes, 96 targets")
    bad = work / "runs/cache-bad"
    shutil.copytree(work / "runs/cache", bad)
    shard = bad / SHARD1
    data = bytearray(shard.read_bytes())

    data[len(data) // 2] ^= 0x10
    shard.write_bytes(bytes(data))
    result = chimera(work, "cache", "verify", bad, ok=False)
    assert result.returncode == 2 and f"{shard}: sha256 mismatch" in result.stderr, result.stderr

    shard.write_bytes(bytes(data[: len(data) // 2]))
    result = chimera(work, "cache", "verify", bad, ok=False)
    assert result.returncode == 2 and f"{shard}: " in result.stderr and "truncated" in result.stderr, result.stderr

    shard.unlink()
    result = chimera(work, "cache", "verify", bad, ok=False)
    assert result.returncode == 2 and f"{shard}: missing" in result.stderr, result.stderr
    # ...and the distiller refuses to start on it.
    result = chimera(work, "distill", "--config", TINY, "train.steps=1", "distill.teacher_checkpoint=runs/teacher",
                     f"distill.cache={bad}", "distill.out=runs/d-bad", ok=False)
    assert result.returncode == 2 and str(shard) in result.stderr, result.stderr


def test_distillation_refuses_a_cache_of_another_teacher_data_set_plan_or_shape(work):
    def distill(*overrides):
        result = chimera(work, "distill", "--config", TINY, "train.steps=1", "distill.cache=runs/cache",
                         "distill.out=runs/d-refused", *overrides, ok=False)
        assert result.returncode == 2, result.stdout[-2000:] + result.stderr[-2000:]
        assert len(result.stderr.strip().splitlines()) == 1, result.stderr
        return result.stderr

    chimera(work, "train-teacher", "--config", TINY, "train.steps=1", "train.out=runs/teacher-b")
    assert "teacher checkpoint: the cache was built from" in distill("distill.teacher_checkpoint=runs/teacher-b")
    chimera(work, "simulate", "--config", TINY, "data.split=train", "data.seed=99", "data.out=datasets/other.h5")
    err = distill("distill.teacher_checkpoint=runs/teacher", "data.train=datasets/other.h5")
    assert "data set: the cache was built from" in err and "datasets/other.h5" in err
    err = distill("distill.teacher_checkpoint=runs/teacher", "distill.max_len=32")
    assert "segment plan" in err and "max_len=24" in err and "max_len=32" in err, err
    err = distill("distill.teacher_checkpoint=runs/teacher", "model.student.slots=5", "model.teacher.tokens=5")
    assert "target shape" in err, err
    assert "not a teacher-target cache" in distill("distill.teacher_checkpoint=runs/teacher",
                                                   "distill.cache=runs/nowhere")
    # The builder, too, refuses to overwrite a complete cache of other inputs.
    result = build(work, "runs/cache", "cache.dtype=float16", ok=False)
    assert result.returncode == 2 and "cache.dtype" in result.stderr, result.stderr


def test_float16_cache_is_within_its_documented_bound(work):
    build(work, "runs/cache-f16", "cache.dtype=float16", "cache.compression=4")
    with h5py.File(work / "runs/cache-f16" / SHARD1, "r") as f:
        assert f["targets"].dtype == np.float16 and f["targets"].compression == "gzip"
        half = f["targets"][()].astype(np.float32)
    with h5py.File(work / "runs/cache" / SHARD1, "r") as f:
        full = f["targets"][()]
    relative = np.abs(half - full) / np.maximum(np.abs(full), 6.1e-5)
    assert 0 < relative.max() <= 2.0 ** -11  # FORMAT.md: |x - x16| <= 2^-11 |x| in the normal range
    bf = build(work, "runs/cache-bf16", "cache.dtype=bfloat16")
    with h5py.File(work / "runs/cache-bf16" / SHARD1, "r") as f:
        assert f["targets"].dtype == np.uint16 and f["targets"].attrs["chimera_dtype"] == "bfloat16"
        bits = f["targets"][()].astype(np.uint32) << 16
    assert np.abs(bits.view(np.float32) - full).max() <= 2.0 ** -8 * np.abs(full).max()


def test_bench_cache_prints_json_records(work):
    result = chimera(work, "bench", "cache", "--config", TINY, "--json", "--repeats", "1")
    records = json.loads(result.stdout)
    records = records["records"] if isinstance(records, dict) else records
    cases = {(r["case"], r.get("targets")) for r in records}
    assert {("build", None), ("distill-step", "cache"), ("distill-step", "live"), ("distill-step", "none")} <= cases
    assert all(r.get("median_ms", 1) > 0 for r in records)


def test_a_pose_embedding_teacher_caches_what_it_serves_live(work):
    """model.teacher.pose_embedding=newest: each frame's pose relative to the prefix's newest frame
    enters the teacher (integrated from the odometry per prefix). The cache encodes whole-episode
    prefixes, the live teacher the batch's frames: the same targets either way (that the poses
    change the bottleneck is tests/models/teacher_test.cpp's)."""
    pose = "model.teacher.pose_embedding=newest"
    chimera(work, "train-teacher", "--config", TINY, "train.steps=2", pose, "train.out=runs/teacher-pose")
    chimera(work, "build-cache", "--config", TINY, "distill.teacher_checkpoint=runs/teacher-pose",
            "cache.out=runs/cache-pose")
    common = ["--config", TINY, "train.steps=2", "distill.teacher_checkpoint=runs/teacher-pose", *EQUIVALENCE]
    chimera(work, "distill", *common, "distill.teacher=live", "distill.out=runs/dp-live")
    chimera(work, "distill", *common, "distill.teacher=cache", "distill.cache=runs/cache-pose",
            "distill.out=runs/dp-cache")
    assert max_abs_diff(work, "runs/dp-live", "runs/dp-cache") <= 1e-5
    config = (work / "runs" / "teacher-pose" / "config.yaml").read_text()
    assert "pose_embedding: newest" in config
