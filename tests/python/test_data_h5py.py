"""h5py reads the episode files `chimera simulate` writes (data/SCHEMA.md)."""
import hashlib
import json
import os
import subprocess

import h5py
import numpy as np
import pytest

BIN = os.environ.get("CHIMERA_BIN", "build/chimera")
SRC = os.environ.get("CHIMERA_SOURCE_DIR", ".")
TINY = os.path.join(SRC, "configs", "tiny.yaml")


def simulate(out, *overrides):
    cmd = [BIN, "simulate", "--config", TINY, "data.split=train", "data.episodes=3",
           "data.episode_length=40", "data.alt_per_episode=6", f"data.out={out}", *overrides]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def episode_file(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("sim") / "train.h5")
    r = simulate(out)
    assert r.returncode == 0, r.stderr
    return out


def test_compressed_images_are_gzip_chunks_of_one_image(tmp_path):
    out = str(tmp_path / "gzip.h5")
    r = simulate(out, "data.compression=4")
    assert r.returncode == 0, r.stderr
    with h5py.File(out, "r") as f:
        for name in ("frames/rgb", "alt/rgb"):
            assert f[name].chunks == (1, 1, 28, 28, 3) and f[name].compression == "gzip", name


def quat_mul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def quat_rot(q, v):
    p = quat_mul(quat_mul(q, np.r_[0.0, v]), q * np.array([1, -1, -1, -1]))
    return p[1:]


def test_schema(episode_file):
    with h5py.File(episode_file, "r") as f:
        assert f.attrs["schema_version"] == 1
        assert f.attrs["split"] == "train"
        assert f.attrs["image_size"] == 28
        assert f.attrs["forward_m"] == pytest.approx(0.10)
        assert f.attrs["turn_deg"] == pytest.approx(5.0)
        assert f.attrs["simulator"].startswith("chimera-sim")
        shapes = {"frames/rgb": ((3, 40, 28, 28, 3), np.uint8), "frames/pose": ((3, 40, 7), np.float32),
                  "frames/odometry": ((3, 40, 7), np.float32), "alt/rgb": ((3, 6, 28, 28, 3), np.uint8),
                  "alt/pose": ((3, 6, 7), np.float32), "alt/first_seen": ((3, 6), np.int32),
                  "episodes/length": ((3,), np.int32), "episodes/scene_seed": ((3,), np.int64)}
        for name, (shape, dtype) in shapes.items():
            assert f[name].shape == shape, name
            assert f[name].dtype == dtype, name
        # Uncompressed images are contiguous: image (e, t) is 28 * 28 * 3 bytes at a fixed offset
        # (what data/direct_frames.h reads without HDF5).
        for name in ("frames/rgb", "alt/rgb"):
            assert f[name].chunks is None and f[name].compression is None, name
        rgb, base = f["frames/rgb"][()], f["frames/rgb"].id.get_offset()
        with open(episode_file, "rb") as raw:
            raw.seek(base + (2 * 40 + 17) * 28 * 28 * 3)
            assert raw.read(28 * 28 * 3) == rgb[2, 17].tobytes()
        assert (f["episodes/length"][()] == 40).all()
        fs = f["alt/first_seen"][()]
        assert ((fs >= 0) & (fs < 40)).all()
        manifest = json.loads(f.attrs["manifest"])
        for name in shapes:
            assert manifest["sha256"][name] == hashlib.sha256(f[name][()].tobytes()).hexdigest(), name
    side = json.load(open(episode_file + ".manifest.json"))
    assert side["data_sha256"] == manifest["data_sha256"]
    assert side["file_sha256"] == hashlib.sha256(open(episode_file, "rb").read()).hexdigest()
    assert side["counts"]["episodes"] == 3 and side["motion"]["forward_m"] == pytest.approx(0.10)


def test_odometry_integrates_to_poses(episode_file):
    with h5py.File(episode_file, "r") as f:
        poses, odom = f["frames/pose"][0].astype(np.float64), f["frames/odometry"][0].astype(np.float64)
    t, q = poses[0, :3].copy(), poses[0, 3:].copy()
    for k in range(1, len(poses)):
        t = t + quat_rot(q, odom[k, :3])
        q = quat_mul(q, odom[k, 3:])
        assert np.allclose(t, poses[k, :3], atol=1e-3)
        assert abs(abs(np.dot(q / np.linalg.norm(q), poses[k, 3:])) - 1) < 1e-5


def test_odometry_error_drifts_from_the_poses_and_is_in_the_manifest(episode_file, tmp_path):
    """With data.odometry_error the stored odometry is an estimate: the poses and images are
    those of the exact file, the integrated odometry drifts away from the poses, and the manifest
    records the error model."""
    noisy = str(tmp_path / "noisy.h5")
    r = simulate(noisy, "data.odometry_error.scale_std=0.05", "data.odometry_error.yaw_drift_std=0.05",
                 "data.odometry_error.trans_per_m=0.05")
    assert r.returncode == 0, r.stderr
    with h5py.File(noisy, "r") as f, h5py.File(episode_file, "r") as exact:
        assert np.array_equal(f["frames/pose"][()], exact["frames/pose"][()])
        assert np.array_equal(f["frames/rgb"][0], exact["frames/rgb"][0])
        odom, true_odom = f["frames/odometry"][0].astype(np.float64), exact["frames/odometry"][0].astype(np.float64)
        moved = np.linalg.norm(true_odom[1:, :3], axis=1) > 0
        assert np.array_equal(np.linalg.norm(odom[1:, :3], axis=1) > 0, moved)  # a blocked step stays one
        assert not np.allclose(odom[1:][moved], true_odom[1:][moved], atol=1e-4)
        manifest = json.loads(f.attrs["manifest"])
    assert manifest["odometry_error"]["scale_std"] == 0.05
    assert manifest["odometry_error"]["yaw_drift_std"] == 0.05
    assert manifest["odometry_error"]["rot_per_rad"] == 0.0


def test_deterministic(episode_file, tmp_path):
    again = str(tmp_path / "again.h5")
    assert simulate(again, "data.threads=1").returncode == 0
    assert open(again, "rb").read() == open(episode_file, "rb").read()


def verify(path):
    return subprocess.run([BIN, "simulate", "--verify", str(path)], capture_output=True, text=True, timeout=120)


def one_line_error(r, *fragments):
    assert r.returncode == 1, (r.returncode, r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("chimera: error:"), r.stderr
    for frag in fragments:
        assert frag in lines[0], lines[0]


def test_verify_accepts_good_file(episode_file):
    r = verify(episode_file)
    assert r.returncode == 0 and "ok" in r.stdout, r.stderr


def test_bad_inputs_are_one_line_exit_1(episode_file, tmp_path):
    one_line_error(verify(tmp_path / "missing.h5"), "missing.h5", "no such file")
    (tmp_path / "text.h5").write_text("not an hdf5 file")
    one_line_error(verify(tmp_path / "text.h5"), "text.h5", "not an HDF5 file")
    data = open(episode_file, "rb").read()
    (tmp_path / "cut.h5").write_bytes(data[: len(data) // 2])
    one_line_error(verify(tmp_path / "cut.h5"), "cut.h5")

    def edited(name, edit):
        path = tmp_path / name
        path.write_bytes(data)
        with h5py.File(path, "r+") as f:
            edit(f)
        return path

    def drop(f):
        del f["alt/first_seen"]
    one_line_error(verify(edited("nods.h5", drop)), "nods.h5", "alt/first_seen", "missing dataset")

    def version(f):
        f.attrs["schema_version"] = 7
    one_line_error(verify(edited("ver.h5", version)), "ver.h5", "schema_version 7")

    def dtype(f):
        del f["frames/pose"]
        f["frames/pose"] = np.zeros((3, 40, 7), np.float64)
    one_line_error(verify(edited("dtype.h5", dtype)), "dtype.h5", "frames/pose", "wrong dtype")

    def shape(f):
        del f["frames/odometry"]
        f["frames/odometry"] = np.zeros((3, 39, 7), np.float32)
    one_line_error(verify(edited("shape.h5", shape)), "shape.h5", "frames/odometry", "wrong shape")

    def length(f):
        f["episodes/length"][1] = 41
    one_line_error(verify(edited("len.h5", length)), "len.h5", "episodes/length[1] = 41")

    def first_seen(f):
        f["alt/first_seen"][2, 0] = 40
    one_line_error(verify(edited("fs.h5", first_seen)), "fs.h5", "alt/first_seen[2, 0] = 40")


def test_failed_simulate_is_one_line_exit_1(tmp_path):
    blocker = tmp_path / "blocker"
    blocker.write_text("x")
    r = simulate(str(blocker / "x.h5"))
    assert r.returncode == 1
    assert len(r.stderr.strip().splitlines()) == 1 and "chimera: error:" in r.stderr
    assert not (blocker / "x.h5").exists()
