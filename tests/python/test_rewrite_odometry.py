"""scripts/rewrite_odometry.py on a real simulated file, read back with h5py: scaled steps by
hand, identity odometry, everything but the odometry untouched, a missing file one line, exit 1."""
import subprocess
import sys

import h5py
import numpy as np

from conftest import SOURCE_DIR, run_chimera

SCRIPT = str(SOURCE_DIR / "scripts" / "rewrite_odometry.py")


def simulate(tmp_path):
    out = tmp_path / "ep.h5"
    r = run_chimera("simulate", "--config", SOURCE_DIR / "configs" / "tiny.yaml", "data.split=test",
                    "data.episodes=2", "data.episode_length=30", "data.alt_per_episode=2",
                    "data.forward_m=0.25", "data.turn_deg=10", f"data.out={out}", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    return out


def rewrite(*args):
    return subprocess.run([sys.executable, SCRIPT, *map(str, args)], capture_output=True, text=True, timeout=60)


def test_scaled_and_identity_odometry(tmp_path):
    source = simulate(tmp_path)
    assert rewrite(source, tmp_path / "scaled.h5", "--scale", "0.4", "0.5").returncode == 0
    assert rewrite(source, tmp_path / "identity.h5", "--identity").returncode == 0
    with h5py.File(source) as a, h5py.File(tmp_path / "scaled.h5") as b, h5py.File(tmp_path / "identity.h5") as c:
        u, v, w = (f["frames/odometry"][()].astype(np.float64) for f in (a, b, c))
        for name in ("frames/rgb", "frames/pose", "alt/pose"):
            assert np.array_equal(a[name][()], b[name][()]) and np.array_equal(a[name][()], c[name][()]), name
    steps = np.linalg.norm(u[:, 1:, :3], axis=-1)
    assert np.allclose(steps[steps > 0], 0.25, atol=1e-5)  # the test-shift forward step ...
    assert np.allclose(np.linalg.norm(v[:, 1:, :3], axis=-1)[steps > 0], 0.10, atol=1e-5)  # ... as 10 cm
    turns = np.degrees(2 * np.arctan2(u[..., 5], u[..., 3]))
    scaled_turns = np.degrees(2 * np.arctan2(v[..., 5], v[..., 3]))
    assert np.allclose(scaled_turns, turns / 2, atol=1e-3) and np.abs(turns).max() > 9.99  # 10 deg -> 5 deg
    assert np.allclose(w[..., :3], 0) and np.allclose(w[..., 3], 1) and np.allclose(w[..., 4:], 0)


def test_missing_source_is_one_line_exit_1(tmp_path):
    r = rewrite(tmp_path / "missing.h5", tmp_path / "out.h5", "--identity")
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1 and "missing.h5" in r.stderr, r.stderr
