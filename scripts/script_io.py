"""Command-line pieces the result scripts share (table1.py, teacher_json.py, perf_summary.py)."""
import sys
from pathlib import Path


def named_paths(specs, script):
    """["test-shift=runs/eval", ...] -> [("test-shift", "runs/eval"), ...]; a malformed one ends
    the script with a one-line error naming it."""
    out = []
    for spec in specs:
        name, sep, path = spec.partition("=")
        if not sep or not name or not path:
            sys.exit(f"{script}: --protocol {spec!r}: expected NAME=EVAL_DIR")
        out.append((name, path))
    return out


def write_or_print(text, path=None):
    """`text` (newline-terminated) into `path`, or on stdout without one."""
    if path:
        Path(path).write_text(text)
    else:
        sys.stdout.write(text)
