#!/usr/bin/env python3
"""Table 1 as data: reads one `chimera eval` folder per protocol (results.json and predictions.h5,
eval.save_predictions=true) and writes table1.json and table1.md beside the paper's numbers.
  scripts/table1.py --protocol test-shift=EVAL_DIR [--protocol train-motion=EVAL_DIR ...]
                    [--json OUT.json] [--markdown OUT.md] [--samples 2000] [--seed 0]
Per protocol and T (Table 1's queries, memory M_T): each model's accuracies at 1m/10°, 1m/90°,
2m/90° (in %, from results.json's counts), the observation-blind prior (per column the better of
the identity pose and the best constant translation, prior_baseline.py), the query count, and,
when the eval holds a Chimera and a Kinaema run, Chimera - Kinaema at 2m/90° with its paired-
bootstrap 95 % interval over episodes (compare_models.py) as [low, estimate, high]. Checkpoint
sha256s (of each checkpoint's manifest.yaml) come from results.json; a model evaluated under two
protocols must be the same checkpoint in both."""
import argparse
import json
import sys
from pathlib import Path

from compare_models import compare
from prior_baseline import baseline_rows
from script_io import named_paths, write_or_print

# The paper's Table 1 (RPE-test, its test-shift protocol): T = 200 then T = 800, % at 1m/10°, 1m/90°, 2m/90°.
PAPER = {
    "LBHT": ([44, 56, 72], [16, 22, 44]),
    "MooG": ([0, 5, 14], [0, 3, 9]),
    "LRU": ([4, 18, 34], [2, 9, 20]),
    "EMA": ([6, 18, 34], [3, 11, 24]),
    "xLSTM": ([8, 23, 47], [5, 13, 29]),
    "GRU": ([12, 32, 56], [4, 14, 31]),
    "Kinaema": ([21, 41, 63], [10, 21, 37]),
    "Chimera": ([36, 49, 70], [18, 25, 45]),
}
ROW_ORDER = ["LBHT", "History Transformer", "MooG", "LRU", "EMA", "xLSTM", "GRU", "Kinaema", "Chimera"]


def row_label(model):
    """Table 1's row name of a results.json model: by kind, else its display name (GRU, ...); a
    second run of a kind keeps its folder ("Chimera [chimera-lambda-0.01]")."""
    base = {"teacher": "LBHT", "history": "History Transformer", "chimera": "Chimera"}.get(model["kind"])
    name = model["name"]
    folder = name[name.index(" ["):] if " [" in name else ""
    if base is None:
        base = name.split(" [")[0]
    return base + folder


def protocol_table(eval_dir, samples, seed):
    """({T: entry}, {label: sha256}) of one eval folder."""
    eval_dir = Path(eval_dir)
    results_path, predictions = eval_dir / "results.json", eval_dir / "predictions.h5"
    for path in (results_path, predictions):
        if not path.exists():
            sys.exit(f"table1: {path} does not exist (run chimera eval with eval.save_predictions=true)")
    results = json.loads(results_path.read_text())
    if results.get("schema") != "chimera.eval_results":
        sys.exit(f"table1: {results_path}: not a chimera eval results.json")
    labels = {m["name"]: row_label(m) for m in results["models"]}
    checkpoints = {labels[m["name"]]: m["checkpoint"]["sha256"] for m in results["models"]}
    priors = {}
    for row in baseline_rows(str(predictions)):
        prior = [max(a, b) for a, b in zip(row["identity"], row["best_constant"])]
        priors.setdefault(row["seq_len"], (prior, row["queries"]))
    table = {}
    for model in results["models"]:
        for cell in model["table"]:
            acc = cell["accuracy"]
            entry = table.setdefault(str(cell["seq_len"]), {"models": {}})
            entry["models"][labels[model["name"]]] = (
                [100.0 * w / acc["total"] for w in acc["within"]] if acc["total"] else [None, None, None])
            entry["queries"] = acc["total"]
    for seq_len, entry in table.items():
        prior, queries = priors.get(int(seq_len), ([None] * 3, 0))
        entry["prior"] = prior
        if queries and queries != entry["queries"]:
            sys.exit(f"table1: {eval_dir}: results.json counts {entry['queries']} queries at T = {seq_len}, "
                     f"predictions.h5 {queries}")
    first = lambda base: next((name for name, label in labels.items() if label.split(" [")[0] == base), None)
    chimera, kinaema = first("Chimera"), first("Kinaema")  # a λ sweep: the first Chimera run
    if chimera and kinaema:
        for row in compare(str(predictions), chimera, kinaema, samples, seed):
            table[str(row["seq_len"])]["chimera_minus_kinaema_2m90"] = [row["low"][2], row["difference"][2],
                                                                        row["high"][2]]
    return table, checkpoints


def build(protocols, samples=2000, seed=0):
    out = {"protocols": {}, "checkpoints": {}}
    for name, eval_dir in protocols:
        table, checkpoints = protocol_table(eval_dir, samples, seed)
        out["protocols"][name] = table
        for label, sha in checkpoints.items():
            if out["checkpoints"].setdefault(label, sha) != sha:
                sys.exit(f"table1: {label} is another checkpoint under {name} ({sha[:12]}) than before "
                         f"({out['checkpoints'][label][:12]})")
    return out


def fmt(values):
    return " / ".join("–" if v is None else f"{v:.1f}" for v in values)


def markdown(table):
    lines = ["# Table 1", "",
             "Mem-RPE accuracy (%) at 1m/10° / 1m/90° / 2m/90°, Table 1's queries (memory M_T). *prior*: the",
             "better observation-blind predictor per column (identity pose, best constant translation). The paper's",
             "numbers are its RPE-test (the test-shift protocol): compare them with that protocol only.", ""]
    for protocol, by_len in table["protocols"].items():
        lengths = sorted(by_len, key=int)
        lines += [f"## {protocol}", "", "| Model | " + " | ".join(f"T = {t}" for t in lengths) +
                  (" | paper (RPE-test) T = 200 | T = 800 |" if protocol == "test-shift" else " |"),
                  "|:--|" + "--:|" * len(lengths) + (":-:|:-:|" if protocol == "test-shift" else "")]
        labels = sorted({label for t in lengths for label in by_len[t]["models"]},
                        key=lambda l: (ROW_ORDER.index(l.split(" [")[0]) if l.split(" [")[0] in ROW_ORDER else 99, l))
        for label in labels:
            cells = [fmt(by_len[t]["models"].get(label, [None] * 3)) for t in lengths]
            paper = PAPER.get(label)
            extra = ([fmt(paper[0]), fmt(paper[1])] if paper else ["", ""]) if protocol == "test-shift" else []
            lines.append(f"| {label} | " + " | ".join(cells + extra) + " |")
        lines.append("| *prior* | " + " | ".join(fmt(by_len[t]["prior"]) for t in lengths) +
                     (" | | |" if protocol == "test-shift" else " |"))
        lines.append("")
        lines.append("queries: " + ", ".join(f"{by_len[t]['queries']} at T = {t}" for t in lengths) + ".")
        for t in lengths:
            interval = by_len[t].get("chimera_minus_kinaema_2m90")
            if interval:
                lines.append(f"Chimera − Kinaema at 2m/90°, T = {t}: {interval[1]:+.1f} points, 95 % paired-bootstrap "
                             f"interval [{interval[0]:+.1f}, {interval[2]:+.1f}].")
        lines.append("")
    lines += ["## Checkpoints (sha256 of manifest.yaml)", ""]
    lines += [f"- {label}: `{sha}`" for label, sha in table["checkpoints"].items()]
    return "\n".join(lines) + "\n"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protocol", action="append", required=True, metavar="NAME=EVAL_DIR",
                        help="a protocol's eval folder, e.g. test-shift=runs/repro/eval")
    parser.add_argument("--json", help="write table1.json here (default: print it)")
    parser.add_argument("--markdown", help="write table1.md here")
    parser.add_argument("--samples", type=int, default=2000, help="bootstrap resamples")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    table = build(named_paths(args.protocol, "table1"), args.samples, args.seed)
    write_or_print(json.dumps(table, indent=1) + "\n", args.json)
    if args.markdown:
        Path(args.markdown).write_text(markdown(table))


if __name__ == "__main__":
    main()
