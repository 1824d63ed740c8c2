"""scripts/perf_summary.py: issue 30's docs/perf/summary.json from bench JSONs. Read from a real
tiny `chimera bench ... --reference --json` run (our figures and the reference's must be the
records' own), and the selection rules on hand-made records: the fastest of our variants at the
case's batch and T, the best cache rate, the repro case from its own file, one device only."""
import json
import subprocess
import sys

from conftest import SOURCE_DIR, run_chimera

SCRIPT = str(SOURCE_DIR / "scripts" / "perf_summary.py")
TINY = SOURCE_DIR / "configs" / "tiny.yaml"


def summary(tmp_path, *args):
    r = subprocess.run([sys.executable, SCRIPT, *map(str, args), "--commit", "abc123"], capture_output=True,
                       text=True, timeout=60)
    return r, (json.loads(r.stdout) if r.returncode == 0 else None)


def write(tmp_path, name, records):
    path = tmp_path / name
    path.write_text(json.dumps(records))
    return path


def test_a_real_bench_run_is_summarised_with_its_own_figures(tmp_path):
    r = run_chimera("bench", "student-step", "--config", TINY, "--device", "cpu", "--repeats", "2", "--warmup", "1",
                    "--batch-sizes", "1", "--reference", "--json", timeout=300)
    assert r.returncode == 0, r.stderr
    path = tmp_path / "bench-student-step.json"
    path.write_text(r.stdout)
    records = json.loads(r.stdout)
    done, s = summary(tmp_path, path)
    assert done.returncode == 0, done.stderr
    assert s["commit"] == "abc123" and s["device"] == records[0]["device"]
    b1 = s["cases"]["student-step-b1"]
    ours = [x for x in records if x["case"] == "student-step" and x["batch"] == 1]
    fastest = min(ours, key=lambda x: x["median_ms"])
    assert b1["ours_ms"] == fastest["median_ms"] and b1["eager_ref_ms"] == fastest["ref_median_ms"] > 0
    assert b1["compiled_ref_ms"] is None  # no --compile-reference in this run
    assert set(s["cases"]) == {"student-step-b1"}


def test_selection_rules_on_hand_made_records(tmp_path):
    paper = write(tmp_path, "paper.json", [
        {"case": "student-train", "device": "H100", "batch": 32, "T": 200, "graph_rollout": 0, "median_ms": 3000.0,
         "ref_median_ms": 4200.0, "peak_mem_bytes": 10, "ref_peak_mem_bytes": 9},
        {"case": "student-train", "device": "H100", "batch": 32, "T": 200, "graph_rollout": 1, "median_ms": 2500.0,
         "ref_median_ms": 4200.0, "compiled_ref_median_ms": 3100.0, "peak_mem_bytes": 12, "ref_peak_mem_bytes": 9},
        {"case": "student-train/reference", "device": "H100", "batch": 32, "T": 200, "median_ms": 4200.0},
        {"case": "teacher-train", "device": "H100", "batch": 32, "T": 200, "median_ms": 700.0},
        {"case": "teacher-train", "device": "H100", "batch": 32, "T": 400, "median_ms": 1400.0,
         "ref_median_ms": 1500.0},
        {"case": "student-step", "device": "H100", "batch": 1, "variant": "eager", "median_ms": 9.0},
        {"case": "student-step", "device": "H100", "batch": 1, "variant": "graph-overlap", "median_ms": 1.6},
        {"case": "student-step", "device": "H100", "batch": 32, "variant": "graph", "median_ms": 3.1},
        {"case": "build", "device": "H100", "targets_per_s": 900.0},
        {"case": "build", "device": "H100", "targets_per_s": 1100.0},
        {"case": "distill-step", "device": "H100", "batch": 32, "T": 200, "median_ms": 2900.0},
    ])
    repro = write(tmp_path, "repro.json", [
        {"case": "student-train", "device": "H100", "batch": 128, "T": 100, "graph_rollout": 1, "median_ms": 500.0,
         "seq_per_s": 256.0},
        {"case": "student-train", "device": "H100", "batch": 32, "T": 100, "graph_rollout": 1, "median_ms": 340.0,
         "seq_per_s": 94.0},
    ])
    done, s = summary(tmp_path, paper, "--repro", repro)
    assert done.returncode == 0, done.stderr
    c = s["cases"]
    assert c["student-train"]["ours_ms"] == 2500.0 and c["student-train"]["variant"] == "graph_rollout=1"
    assert c["student-train"]["compiled_ref_ms"] == 3100.0 and c["student-train"]["ours_peak_bytes"] == 12
    assert c["teacher-train"]["ours_ms"] == 1400.0 and c["teacher-train"]["T"] == 400  # T = 400, not the faster 200
    assert c["student-step-b1"]["ours_ms"] == 1.6 and c["student-step-b1"]["variant"] == "graph-overlap"
    assert c["student-step-b32"]["ours_ms"] == 3.1 and c["student-step-b32"]["eager_ref_ms"] is None
    assert c["cache-build"]["targets_per_s"] == 1100.0
    assert c["repro-student-train"]["seq_per_s"] == 256.0 and c["repro-student-train"]["batch"] == 128
    assert s["device"] == "H100"


def test_records_of_two_devices_or_of_no_case_are_refused(tmp_path):
    a = write(tmp_path, "a.json", [{"case": "build", "device": "H100", "targets_per_s": 1.0}])
    b = write(tmp_path, "b.json", [{"case": "build", "device": "H200", "targets_per_s": 2.0}])
    done, _ = summary(tmp_path, a, b)
    assert done.returncode != 0 and "several devices" in done.stderr and "H200" in done.stderr
    empty = write(tmp_path, "e.json", [{"case": "loader", "device": "H100", "median_ms": 1.0}])
    done, _ = summary(tmp_path, empty)
    assert done.returncode != 0 and "no record" in done.stderr
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    done, _ = summary(tmp_path, bad)
    assert done.returncode != 0 and "bad.json" in done.stderr
