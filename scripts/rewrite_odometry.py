#!/usr/bin/env python3
"""Copies an episode file with its odometry rewritten, for probing what a trained model reads
from u_t (docs/results/2026-12-21-teacher-shift-ablation): images, poses and queries stay as
they are, so the ground truth is unchanged and only the odometry input differs.

  scripts/rewrite_odometry.py IN.h5 OUT.h5 --scale 0.4 0.5   # translations x0.4, turn angles x0.5
  scripts/rewrite_odometry.py IN.h5 OUT.h5 --identity         # every step reports no motion

The copy's manifest no longer matches its odometry: it is a probe, not a data set."""
import argparse
import shutil
import sys

import h5py
import numpy as np


def yaw_quaternions(yaw):
    zero = np.zeros_like(yaw)
    return np.stack([np.cos(yaw / 2), zero, np.sin(yaw / 2), zero], -1)


def rewrite(odometry, scale=None, identity=False):
    """odometry (..., 7) yaw-only (the simulator's) -> the rewritten copy."""
    out = np.zeros_like(odometry)
    if identity:
        out[..., 3] = 1.0
        return out
    translation_scale, turn_scale = scale
    out[..., :3] = odometry[..., :3] * translation_scale
    yaw = 2 * np.arctan2(odometry[..., 5], odometry[..., 3])
    out[..., 3:] = yaw_quaternions(turn_scale * yaw)
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source")
    parser.add_argument("target")
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--scale", nargs=2, type=float, metavar=("TRANSLATION", "TURN"))
    mode.add_argument("--identity", action="store_true")
    args = parser.parse_args(argv)
    try:
        shutil.copyfile(args.source, args.target)
        with h5py.File(args.target, "r+") as f:
            odometry = f["frames/odometry"][()].astype(np.float64)
            f["frames/odometry"][...] = rewrite(odometry, args.scale, args.identity).astype(np.float32)
    except (OSError, KeyError) as e:
        print(f"rewrite_odometry: {args.source}: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
