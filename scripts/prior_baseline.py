#!/usr/bin/env python3
"""Is a model better than knowing where queries usually are? Reads an eval's predictions.h5
(chimera eval eval.save_predictions=true) and prints, per model and sequence length (Table 1's
queries, memory_step == seq_len): its accuracy, the spread of its predicted translations, and
the accuracy of two predictors that ignore the observations: the identity pose (zero
translation, no rotation) and the best constant translation for these queries (their
coordinate-wise median, with identity rotation; an oracle: it sees the answers).
--gate POINTS exits 1 unless every model leads the better of the two by more than POINTS at
(2 m, 90 deg), Table 1's loosest column, e.g. before a teacher's targets are cached.
  scripts/prior_baseline.py PREDICTIONS.h5 [--markdown] [--gate POINTS]"""
import argparse
import sys

import h5py
import numpy as np

THRESHOLDS = [(1.0, 10.0), (1.0, 90.0), (2.0, 90.0)]  # metres, degrees: Table 1's columns


def identity_rotation_error_deg(true_rotation):
    """Geodesic angle between identity and each (N, 3, 3) rotation."""
    trace = np.trace(true_rotation, axis1=1, axis2=2)
    return np.degrees(np.arccos(np.clip((trace - 1.0) / 2.0, -1.0, 1.0)))


def accuracies(translation_error, rotation_error):
    return [100.0 * np.mean((translation_error < m) & (rotation_error < d)) for m, d in THRESHOLDS]


def read_predictions(predictions, keys):
    """(model names, {key: column}) of a predictions.h5."""
    with h5py.File(predictions, "r") as f:
        names = [n.decode() if isinstance(n, bytes) else n for n in f["model_names"][()]]
        return names, {k: f[k][()] for k in keys}


def baseline_rows(predictions):
    """Per model and sequence length: a dict with name, seq_len, queries, model / identity /
    best_constant accuracies (3 thresholds each), spread (of the predicted translations, m) and
    true_spread."""
    names, cols = read_predictions(predictions, ["model", "seq_len", "memory_step", "pred_translation",
                                                 "true_translation", "true_rotation", "translation_error_m",
                                                 "rotation_error_deg"])
    rows = []
    for m, name in enumerate(names):
        for seq_len in sorted(set(cols["seq_len"].tolist())):
            sel = (cols["model"] == m) & (cols["seq_len"] == seq_len) & (cols["memory_step"] == seq_len)
            if not sel.any():
                continue
            true_t = cols["true_translation"][sel]
            true_r_err = identity_rotation_error_deg(cols["true_rotation"][sel].reshape(-1, 3, 3))
            rows.append({
                "name": name, "seq_len": seq_len, "queries": int(sel.sum()),
                "model": accuracies(cols["translation_error_m"][sel], cols["rotation_error_deg"][sel]),
                "spread": float(np.linalg.norm(cols["pred_translation"][sel].std(axis=0))),
                "true_spread": float(np.linalg.norm(true_t.std(axis=0))),
                "identity": accuracies(np.linalg.norm(true_t, axis=1), true_r_err),
                "best_constant": accuracies(np.linalg.norm(true_t - np.median(true_t, axis=0), axis=1), true_r_err),
            })
    return rows


def gate_failures(rows, points):
    """One line per row whose model does not lead the better observation-blind predictor by more
    than `points` at (2 m, 90 deg); empty when every row does."""
    failures = []
    for r in rows:
        blind = max(r["identity"][-1], r["best_constant"][-1])
        if not r["model"][-1] > blind + points:
            failures.append(f"{r['name']} at T = {r['seq_len']}: {r['model'][-1]:.1f} % at 2m/90° is not more than "
                            f"{points:g} points above the observation-blind {blind:.1f} %")
    return failures


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("predictions")
    parser.add_argument("--markdown", action="store_true", help="a markdown table instead of text")
    parser.add_argument("--gate", type=float, metavar="POINTS",
                        help="exit 1 unless every model leads the prior by more than POINTS at 2m/90°")
    args = parser.parse_args()
    rows = baseline_rows(args.predictions)
    if not rows:
        sys.exit(f"prior_baseline: {args.predictions}: no queries at memory_step == seq_len")
    fmt = lambda a: " / ".join(f"{x:.1f}" for x in a)
    if args.markdown:
        print("| Model | T | queries | model (1m/10°, 1m/90°, 2m/90°) | identity pose | best constant | "
              "spread of predicted t (m) | spread of true t (m) |")
        print("|:--|--:|--:|:-:|:-:|:-:|--:|--:|")
        for r in rows:
            print(f"| {r['name']} | {r['seq_len']} | {r['queries']} | {fmt(r['model'])} | {fmt(r['identity'])} | "
                  f"{fmt(r['best_constant'])} | {r['spread']:.2f} | {r['true_spread']:.2f} |")
    else:
        for r in rows:
            print(f"{r['name']:24s} T={r['seq_len']:4d} n={r['queries']:6d} model {fmt(r['model']):18s} "
                  f"identity {fmt(r['identity']):18s} best-constant {fmt(r['best_constant']):18s} "
                  f"spread pred {r['spread']:.2f} m true {r['true_spread']:.2f} m")
    if args.gate is not None:
        failures = gate_failures(rows, args.gate)
        for failure in failures:
            print(f"prior_baseline: {args.predictions}: {failure}", file=sys.stderr)
        sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
