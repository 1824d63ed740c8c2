#!/usr/bin/env python3
"""Is model A better than model B, beyond the noise of the test episodes? Reads an eval's
predictions.h5 (chimera eval eval.save_predictions=true, both models in the same eval, so they
answer the same queries) and prints, per sequence length (Table 1's queries, memory_step ==
seq_len) and threshold: A's accuracy minus B's in points, a 95 % interval from a paired
bootstrap over episodes (episodes are resampled, each keeps all its queries, for both models at
once), and the share of resamples in which A is ahead.
  scripts/compare_models.py PREDICTIONS.h5 A B [--samples 2000] [--seed 0] [--markdown]
A and B are model names as the report prints them, or any part of one that names one model."""
import argparse
import sys

import numpy as np

from prior_baseline import THRESHOLDS, read_predictions


def pick(names, wanted):
    """Index of the model named `wanted` (exactly, or the one name containing it)."""
    if wanted in names:
        return names.index(wanted)
    hits = [i for i, n in enumerate(names) if wanted in n]
    if len(hits) != 1:
        raise SystemExit(f"compare_models: '{wanted}' {'names no' if not hits else 'names several'} model "
                         f"(models: {', '.join(names)})")
    return hits[0]


def per_episode_hits(cols, model, seq_len, episodes):
    """(len(episodes), 3) queries within each threshold, and (len(episodes),) queries, per episode."""
    sel = (cols["model"] == model) & (cols["seq_len"] == seq_len) & (cols["memory_step"] == seq_len)
    index = np.searchsorted(episodes, cols["episode"][sel])
    within = np.stack([(cols["translation_error_m"][sel] < m) & (cols["rotation_error_deg"][sel] < d)
                       for m, d in THRESHOLDS], axis=1)
    hits = np.zeros((len(episodes), len(THRESHOLDS)))
    np.add.at(hits, index, within)
    return hits, np.bincount(index, minlength=len(episodes)).astype(float)


def compare(predictions, a, b, samples=2000, seed=0):
    """One dict per sequence length: seq_len, episodes, queries, a / b accuracies, difference
    (a - b, points), low / high (95 % bootstrap interval) and ahead (share of resamples a > b),
    each a list over the thresholds."""
    names, cols = read_predictions(predictions, ["model", "episode", "seq_len", "memory_step",
                                                 "translation_error_m", "rotation_error_deg"])
    ia, ib = pick(names, a), pick(names, b)
    rng = np.random.default_rng(seed)
    rows = []
    for seq_len in sorted(set(cols["seq_len"].tolist())):
        episodes = np.unique(cols["episode"][(cols["seq_len"] == seq_len) & (cols["memory_step"] == seq_len)])
        hits_a, n_a = per_episode_hits(cols, ia, seq_len, episodes)
        hits_b, n_b = per_episode_hits(cols, ib, seq_len, episodes)
        if not np.array_equal(n_a, n_b):
            raise SystemExit(f"compare_models: {predictions}: {names[ia]} and {names[ib]} answered different "
                             f"queries at T = {seq_len} (not from the same eval?)")
        draws = rng.integers(0, len(episodes), size=(samples, len(episodes)))
        n = n_a[draws].sum(axis=1)[:, None]
        diffs = 100.0 * (hits_a[draws].sum(axis=1) - hits_b[draws].sum(axis=1)) / n  # (samples, 3)
        acc_a, acc_b = 100.0 * hits_a.sum(axis=0) / n_a.sum(), 100.0 * hits_b.sum(axis=0) / n_b.sum()
        rows.append({"seq_len": seq_len, "episodes": len(episodes), "queries": int(n_a.sum()),
                     "a": acc_a.tolist(), "b": acc_b.tolist(), "difference": (acc_a - acc_b).tolist(),
                     "low": np.percentile(diffs, 2.5, axis=0).tolist(),
                     "high": np.percentile(diffs, 97.5, axis=0).tolist(),
                     "ahead": (diffs > 0).mean(axis=0).tolist(), "names": (names[ia], names[ib])})
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("predictions")
    parser.add_argument("a")
    parser.add_argument("b")
    parser.add_argument("--samples", type=int, default=2000, help="bootstrap resamples")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--markdown", action="store_true", help="a markdown table instead of text")
    args = parser.parse_args()
    rows = compare(args.predictions, args.a, args.b, args.samples, args.seed)
    labels = [f"{m:g}m/{d:g}°" for m, d in THRESHOLDS]
    if args.markdown:
        print(f"| T | threshold | {rows[0]['names'][0]} | {rows[0]['names'][1]} | difference | 95 % interval | ahead in |")
        print("|--:|:--|--:|--:|--:|:-:|--:|")
    else:
        print(f"A = {rows[0]['names'][0]}, B = {rows[0]['names'][1]}")
    for r in rows:
        for k, label in enumerate(labels):
            if args.markdown:
                print(f"| {r['seq_len']} | {label} | {r['a'][k]:.1f} | {r['b'][k]:.1f} | {r['difference'][k]:+.1f} | "
                      f"[{r['low'][k]:+.1f}, {r['high'][k]:+.1f}] | {100 * r['ahead'][k]:.0f} % |")
            else:
                print(f"T={r['seq_len']:4d} {label:8s} A {r['a'][k]:5.1f} B {r['b'][k]:5.1f} A-B {r['difference'][k]:+5.1f} "
                      f"95% [{r['low'][k]:+5.1f}, {r['high'][k]:+5.1f}] A ahead in {100 * r['ahead'][k]:3.0f}% "
                      f"({r['episodes']} episodes, {r['queries']} queries)")


if __name__ == "__main__":
    sys.exit(main())
