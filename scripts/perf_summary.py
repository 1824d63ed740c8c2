#!/usr/bin/env python3
"""docs/perf/summary.json from one GPU call's `chimera bench --json` files (issue 30's format):
the newest figure of every case the speed targets name, each beside the references measured in
the same run, with the device and the commit.
  scripts/perf_summary.py BENCH.json... --commit SHA [--repro REPRO.json] [--out summary.json]
BENCH files hold the paper-size cases (student-train, teacher-train, student-step, cache);
--repro names a `bench student-train` run at the repro size (its seq/s is the repro case).
Per case, ours is the fastest of our variants at the case's batch (and T): what a user gets with
the best settings the bench offers; every figure keeps the variant it came from."""
import argparse
import json
import sys

from script_io import write_or_print

# case name -> (bench case, batch, T or None)
CASES = {
    "student-train": ("student-train", 32, None),
    "teacher-train": ("teacher-train", 32, 400),
    "student-step-b1": ("student-step", 1, None),
    "student-step-b32": ("student-step", 32, None),
}


def read_records(paths):
    records = []
    for path in paths:
        with open(path) as f:
            try:
                data = json.load(f)
            except json.JSONDecodeError as e:
                raise SystemExit(f"perf_summary: {path}: not a bench JSON ({e})")
        if not isinstance(data, list):
            raise SystemExit(f"perf_summary: {path}: expected a list of bench records")
        for r in data:
            records.append(dict(r, source=path))
    return records


def variant_name(r):
    for key in ("variant", "graph_rollout"):
        if key in r:
            return f"{key}={r[key]}" if key == "graph_rollout" else str(r[key])
    return "default"


def timed_case(records, case, batch, length):
    """Our fastest record of `case` at `batch` (and T = length), as summary.json has it; None if absent."""
    mine = [r for r in records if r.get("case") == case and r.get("batch") == batch and "median_ms" in r
            and (length is None or r.get("T") == length)]
    if not mine:
        return None
    best = min(mine, key=lambda r: r["median_ms"])
    return {
        "ours_ms": best["median_ms"],
        "ours_min_ms": best.get("min_ms"),
        "eager_ref_ms": best.get("ref_median_ms"),
        "compiled_ref_ms": best.get("compiled_ref_median_ms"),
        "ours_peak_bytes": best.get("peak_mem_bytes"),
        "eager_ref_peak_bytes": best.get("ref_peak_mem_bytes"),
        "compiled_ref_peak_bytes": best.get("compiled_ref_peak_mem_bytes"),
        "repeats": best.get("repeats"),
        "T": best.get("T"),
        "variant": variant_name(best),
        "source": best["source"],
    }


def summarise(records, repro_records, commit):
    devices = sorted({r["device"] for r in records + repro_records if "device" in r})
    if len(devices) > 1:
        raise SystemExit(f"perf_summary: the records come from several devices ({', '.join(devices)}); "
                         "a summary compares figures of one machine")
    cases = {}
    for name, (case, batch, length) in CASES.items():
        entry = timed_case(records, case, batch, length)
        if entry is not None:
            cases[name] = entry
    # `chimera bench cache` writes its build rate as case "build" (and its distill steps as "distill-step")
    cache = [r for r in records if r.get("case") == "build" and "targets_per_s" in r]
    if cache:
        best = max(cache, key=lambda r: r["targets_per_s"])
        cases["cache-build"] = {"targets_per_s": best["targets_per_s"], "source": best["source"]}
    repro = [r for r in repro_records if r.get("case") == "student-train" and "seq_per_s" in r]
    if repro:
        best = max(repro, key=lambda r: r["seq_per_s"])
        cases["repro-student-train"] = {"seq_per_s": best["seq_per_s"], "batch": best.get("batch"),
                                        "T": best.get("T"), "variant": variant_name(best), "source": best["source"]}
    if not cases:
        raise SystemExit("perf_summary: no record of any summarised case (student-train, teacher-train, "
                         "student-step, cache)")
    return {"device": devices[0] if devices else None, "commit": commit, "cases": cases}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("bench", nargs="+", help="bench --json files (paper sizes)")
    parser.add_argument("--commit", required=True, help="the commit the binary was built from")
    parser.add_argument("--repro", nargs="*", default=[], help="bench student-train files at the repro size")
    parser.add_argument("--out", help="write here (default: stdout)")
    args = parser.parse_args()
    summary = summarise(read_records(args.bench), read_records(args.repro), args.commit)
    write_or_print(json.dumps(summary, indent=2) + "\n", args.out)


if __name__ == "__main__":
    main()
