#!/usr/bin/env python3
"""docs/results/teacher.json (issue 28's format) from one `chimera eval` folder per protocol: a
teacher's accuracies at 1m/10°, 1m/90°, 2m/90° (%) per protocol and T, beside the observation-blind
prior and the query count, and the checkpoint's sha256 (the same checkpoint under every protocol).
  scripts/teacher_json.py --protocol test-shift=EVAL_DIR --protocol train-motion=EVAL_DIR \\
                          --model NAME [--note TEXT] [--out teacher.json]
NAME picks the teacher among the eval's models: its Table-1 label (table1.py: "LBHT", or
"LBHT [folder]" when several teachers were evaluated) or any part of one that names one model."""
import argparse
import json
import sys

from script_io import named_paths, write_or_print
from table1 import build


def pick(labels, wanted):
    if wanted in labels:
        return wanted
    hits = [label for label in labels if wanted in label]
    if len(hits) != 1:
        sys.exit(f"teacher_json: '{wanted}' {'names no' if not hits else 'names several'} model "
                 f"(models: {', '.join(sorted(labels))})")
    return hits[0]


def teacher_summary(protocols, wanted, samples=2000, seed=0):
    table = build(protocols, samples, seed)
    label = pick(list(table["checkpoints"]), wanted)
    out = {"protocols": {}, "checkpoint_sha256": table["checkpoints"][label], "model": label}
    for protocol, by_len in table["protocols"].items():
        out["protocols"][protocol] = {
            seq_len: {"model": entry["models"][label], "prior": entry["prior"], "queries": entry["queries"]}
            for seq_len, entry in sorted(by_len.items(), key=lambda kv: int(kv[0])) if label in entry["models"]}
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protocol", action="append", required=True, metavar="NAME=EVAL_DIR")
    parser.add_argument("--model", required=True)
    parser.add_argument("--note", help="free text kept in the file (e.g. which run this is)")
    parser.add_argument("--out", help="write here (default: stdout)")
    args = parser.parse_args()
    summary = teacher_summary(named_paths(args.protocol, "teacher_json"), args.model)
    if args.note:
        summary["note"] = args.note
    write_or_print(json.dumps(summary, indent=2) + "\n", args.out)


if __name__ == "__main__":
    main()
