"""`chimera bench` model cases and the PyTorch-eager reference (issue 11), on the CPU at tiny sizes.

These check that every case runs and prints valid JSON with the documented fields — not the
timings (benchmarks never assert times). The reference models (bench/reference/chimera_ref.py)
must have exactly our parameter counts: at paper sizes (counted on the meta device, nothing
allocated) and at the tiny config against `chimera info`.
"""
import copy
import json
import os
import shutil
import subprocess
import sys

import pytest

from conftest import CHIMERA_BIN, SOURCE_DIR, run_chimera

sys.path.insert(0, str(SOURCE_DIR / "bench" / "reference"))
import bench_reference  # noqa: E402
import yaml  # noqa: E402

TINY = SOURCE_DIR / "configs" / "tiny.yaml"
COMMON = ["--config", TINY, "--device", "cpu", "--repeats", "2", "--warmup", "1", "--json"]
BASE_FIELDS = {"case", "device", "dtype", "repeats", "warmup", "median_ms"}


def bench(case, *extra, timeout=300):
    r = run_chimera("bench", case, *COMMON, *extra, timeout=timeout)
    assert r.returncode == 0, r.stderr + r.stdout
    records = json.loads(r.stdout)
    assert isinstance(records, list) and records
    return records


def check(records, case, fields):
    mine = [r for r in records if r["case"] == case]
    assert mine, records
    for r in mine:
        missing = (BASE_FIELDS | set(fields)) - set(r)
        assert not missing, f"{case}: missing {missing} in {r}"
        assert r["device"].startswith("cpu") and r["dtype"] == "float32"
        assert r["median_ms"] > 0
    return mine


def test_reference_parameter_counts_at_paper_size():
    counts = bench_reference.count_params({}, meta=True)
    assert counts == {"student": 584117900, "teacher": 862208600}


def test_reference_parameter_counts_match_chimera_info_at_tiny_size():
    r = run_chimera("info", "--config", TINY, "--json")
    assert r.returncode == 0, r.stderr
    ours = json.loads(r.stdout)["params"]
    theirs = bench_reference.count_params(yaml.safe_load(TINY.read_text()), meta=True)
    assert theirs == {"student": ours["student"], "teacher": ours["teacher"]}


def test_reference_recomputes_what_the_config_says_with_the_same_gradients():
    """bench/reference follows train.activation_checkpointing as the C++ models do: `encoder` runs
    every ViT again in backward, `full` also each teacher block and each student update; the
    gradients are those of `none`."""
    import torch
    import chimera_ref as ref
    cfg = yaml.safe_load(TINY.read_text())
    counts = {}

    def counting(cls, name):
        original = getattr(cls, name)

        def wrapper(self, *args, **kwargs):
            # Blocks by width: the teacher's (teacher dim) apart from the ViT's (embed dim).
            key = f"{cls.__name__}:{args[0].shape[-1]}" if cls is ref.TransformerBlock else cls.__name__
            counts[key] = counts.get(key, 0) + 1
            return original(self, *args, **kwargs)
        return wrapper

    def run(mode):
        sizes = ref.ModelSizes.from_config({**cfg, "train": {**cfg.get("train", {}), "activation_checkpointing": mode}})
        torch.manual_seed(0)
        teacher, student = ref.TeacherModel(sizes), ref.StudentModel(sizes)
        torch.manual_seed(1)
        images, odometry = torch.randn(2, 3, 3, sizes.image_size, sizes.image_size), torch.randn(2, 3, 7)
        goals = torch.randn(2, 2, 3, sizes.image_size, sizes.image_size)
        counts.clear()
        teacher.decode(teacher.memory(teacher.encode_frames(images, odometry)), goals).square().mean().backward()
        memory = student.init_memory(2)
        for t, obs in enumerate(student.encode_frames(images, odometry).unbind(1)):
            memory = student.update(memory, obs)
        student.decode(memory, goals).square().mean().backward()
        grads = {n: p.grad.clone() for m in (teacher, student) for n, p in m.named_parameters() if p.grad is not None}
        return dict(counts), grads

    original = {(ref.ViT, "features"), (ref.TransformerBlock, "forward"), (ref.Kinaema, "forward")}
    saved = {(cls, name): getattr(cls, name) for cls, name in original}
    try:
        for cls, name in original:
            setattr(cls, name, counting(cls, name))
        plain_counts, plain = run("none")
        vit, lbht = f"TransformerBlock:{ref.ModelSizes.from_config(cfg).embed_dim}", \
            f"TransformerBlock:{ref.ModelSizes.from_config(cfg).teacher_dim}"
        assert vit != lbht and {vit, lbht} <= plain_counts.keys(), plain_counts
        for mode, again in (("encoder", {"ViT", vit}), ("full", {"ViT", vit, lbht, "Kinaema"})):
            mode_counts, grads = run(mode)
            for name, n in plain_counts.items():
                assert (mode_counts[name] > n) == (name in again), (mode, name, n, mode_counts[name])
            assert grads.keys() == plain.keys()
            for n, g in plain.items():
                assert torch.allclose(grads[n], g, rtol=1e-4, atol=1e-6), (mode, n)
    finally:
        for (cls, name), fn in saved.items():
            setattr(cls, name, fn)


def test_student_step():
    records = bench("student-step", "--batch-sizes", "1,2")
    mine = check(records, "student-step", {"variant", "graphed", "batch", "params", "weight_bytes", "hbm_limit_ms",
                                           "bandwidth_Bps", "sdpa_kernel_memory", "peak_mem_bytes"})
    assert {(r["variant"], r["batch"]) for r in mine} == {("eager", 1), ("eager", 2), ("graph", 1), ("graph", 2)}
    for r in mine:
        assert r["graphed"] == 0  # no CUDA graph on the CPU: the eager fallback
        assert r["hbm_limit_ms"] == pytest.approx(1e3 * r["weight_bytes"] / 3.35e12, rel=1e-4)
        assert r["weight_bytes"] == 4 * r["params"]  # float32 on the CPU


def test_student_step_bandwidth_flag():
    records = bench("student-step", "--batch-sizes", "1", "--no-graph", "--bandwidth", "1e12")
    (r,) = check(records, "student-step", {"hbm_limit_ms"})
    assert r["variant"] == "eager"
    assert r["hbm_limit_ms"] == pytest.approx(1e3 * r["weight_bytes"] / 1e12, rel=1e-4)


def test_teacher_train():
    records = bench("teacher-train", "--batch-sizes", "2", "--lengths", "4,8", "--queries", "2",
                    "--peak-flops", "1e12")
    mine = check(records, "teacher-train", {"batch", "T", "seq_per_s", "tokens_per_s", "flops_per_step", "mfu",
                                            "peak_flops", "sdpa_kernel_transformer", "peak_mem_bytes"})
    assert [r["T"] for r in mine] == [4, 8]
    for r in mine:
        assert r["peak_flops"] == 1e12 and r["mfu"] > 0
        assert r["tokens_per_s"] == pytest.approx(r["seq_per_s"] * r["T"], rel=1e-4)
    assert mine[1]["flops_per_step"] > mine[0]["flops_per_step"]


def test_student_train():
    records = bench("student-train", "--batch-sizes", "2", "--lengths", "6", "--queries", "2")
    (r,) = check(records, "student-train", {"batch", "T", "segments", "steps", "queries_per_segment", "seq_per_s",
                                            "frames_per_s", "mfu", "peak_mem_bytes", "loss"})
    # T = 6 is the whole sequence (the paper's T), cut into 4 segments ending at 2, 3, 5, 6
    assert r["T"] == 6 and r["segments"] == 4 and r["steps"] == 6 and r["queries_per_segment"] == 2
    assert r["queries_per_sequence"] == 8
    # The paper's density: at each end every frame so far and as many alternative views,
    # 2 x (2 + 3 + 5 + 6) = 32 queries, the frames sharing one goal encoding.
    (paper,) = bench("student-train", "--batch-sizes", "2", "--lengths", "6", "--queries", "0")
    assert paper["queries_per_segment"] == 0 and paper["queries_per_sequence"] == 32
    assert paper["flops_per_step"] > r["flops_per_step"] and paper["loss"] > 0


def names_cut_to(summary_name, names, longest=80):
    """The names a summary entry stands for when it was cut: longer than `longest`, same first 77."""
    if not summary_name.endswith("...") or len(summary_name) != longest:
        return []
    prefix = summary_name[:-3]
    return [n for n in names if len(n) > longest and n.startswith(prefix)]


@pytest.mark.parametrize("case, extra, trace_name", [
    ("teacher-train", ["--lengths", "4", "--queries", "2"], "teacher-train-b2-T4"),
    ("student-train", ["--lengths", "4", "--queries", "2"], "student-train-b2-T4"),
    ("student-step", ["--no-graph"], "student-step-eager-b2"),
])
def test_profile_writes_a_chrome_trace_and_a_summary_that_agrees_with_it(tmp_path, case, extra, trace_name):
    records = bench(case, "--batch-sizes", "2", *extra, "--profile", str(tmp_path / "prof"))
    (r,) = check(records, case, {"profile_trace", "profile_wall_ms", "profile_top"})
    trace = json.loads((tmp_path / "prof" / f"{trace_name}.json").read_text())
    assert r["profile_trace"].endswith(f"{trace_name}.json")
    # The summary's entries are "ms calls name"; each named op occurs in the trace that many times.
    top = [entry.split(" ", 2) for entry in r["profile_top"].split("; ")]
    assert len(top) == 12
    ops = [e["name"] for e in trace["traceEvents"] if e.get("cat") == "cpu_op"]
    for ms, calls, name in top[:3]:
        assert float(ms) > 0 and float(ms) <= r["profile_wall_ms"]
    for ms, calls, name in top:  # every entry, cut names included (not only when one ranks in the top 3)
        assert ops.count(name) + len(names_cut_to(name, ops)) == int(calls), name
    assert "profile_gpu_busy_fraction" not in r  # CPU: no kernels to measure


def test_scaling():
    records = bench("scaling", "--lengths", "4,8,16")
    mine = check(records, "scaling", {"model", "batch", "T", "per_step_ms", "peak_mem_bytes"})
    assert sorted((r["model"], r["T"]) for r in mine) == sorted(
        (m, t) for m in ("student", "teacher") for t in (4, 8, 16))


@pytest.mark.parametrize("case,extra", [
    ("student-step", ["--batch-sizes", "1"]),
    ("teacher-train", ["--batch-sizes", "2", "--lengths", "4", "--queries", "2"]),
    ("student-train", ["--batch-sizes", "2", "--lengths", "4", "--queries", "2"]),
])
def test_reference_ratio(case, extra):
    records = bench(case, *extra, "--reference")
    ours = [r for r in records if r["case"] == case]
    theirs = [r for r in records if r["case"] == case + "/reference"]
    assert ours and theirs
    for r in theirs:
        assert r["implementation"] == "pytorch-eager" and r["median_ms"] > 0 and r["device"].startswith("cpu")
    for r in ours:
        assert r["ref_median_ms"] > 0
        assert r["ratio_ours_over_ref"] == pytest.approx(r["median_ms"] / r["ref_median_ms"], rel=1e-4)
        assert r["speedup_vs_ref"] == pytest.approx(1 / r["ratio_ours_over_ref"], rel=1e-4)
    # The same parameter count on both sides.
    assert {r["params"] for r in ours} == {r["params"] for r in theirs}


def test_reference_inference_preparation_changes_no_output():
    """prepare_for_inference (LayerScale folded into the Linear before it, the resized position
    embedding kept) gives the eager model's step outputs, in float32 to rounding."""
    import torch
    import chimera_ref as ref
    cfg = yaml.safe_load(TINY.read_text())
    cfg["model"]["encoder"]["layerscale_init"] = 0.3  # a LayerScale to fold; tiny's 2x2 grid resizes a 4x4 one
    sizes = ref.ModelSizes.from_config(cfg)
    torch.manual_seed(0)
    plain = ref.StudentModel(sizes).eval()
    for p in plain.parameters():  # LayerScale and the rest away from their init values
        p.data.add_(0.05 * torch.randn_like(p))
    prepared = ref.prepare_for_inference(copy.deepcopy(plain), torch.float32)
    torch.manual_seed(1)
    image, odometry = torch.randn(2, 3, sizes.image_size, sizes.image_size), torch.randn(2, 7)
    goals = torch.randn(2, 3, 3, sizes.image_size, sizes.image_size)
    with torch.no_grad():
        for _ in range(2):  # the second call reads the kept position embedding
            m_plain = plain.update(plain.init_memory(2), plain.obs_encoder(image, odometry))
            m_prep = prepared.update(prepared.init_memory(2), prepared.obs_encoder(image, odometry))
            assert torch.allclose(m_prep, m_plain, atol=1e-5)
            assert torch.allclose(prepared.decode(m_prep, goals), plain.decode(m_plain, goals), atol=1e-4)
    assert all(b.ls1 is None and b.ls2 is None for b in prepared.modules() if isinstance(b, ref.TransformerBlock))
    assert any(getattr(v, "frozen_pos_embed", None) for v in prepared.modules() if isinstance(v, ref.ViT))


def test_compiled_reference_is_reported_beside_the_eager_one():
    """--compile-reference: the reference's torch.compile twin, matched to our records as compiled_ref_*."""
    records = bench("student-step", "--batch-sizes", "1", "--compile-reference", timeout=600)
    theirs = {r["variant"]: r for r in records if r["case"] == "student-step/reference"}
    assert set(theirs) == {"eager", "compile-reduce-overhead"}
    ours = [r for r in records if r["case"] == "student-step"]
    assert ours
    for r in ours:
        assert r["ref_median_ms"] == theirs["eager"]["median_ms"]
        assert r["compiled_ref_median_ms"] == theirs["compile-reduce-overhead"]["median_ms"]
        assert r["speedup_vs_compiled_ref"] == pytest.approx(r["compiled_ref_median_ms"] / r["median_ms"], rel=1e-4)


MPIRUN = shutil.which("mpirun")
MPI_FLAGS = ["--oversubscribe", "--allow-run-as-root", "--mca", "btl", "self,vader,tcp",
             "--mca", "btl_vader_single_copy_mechanism", "none"]
SCALING_DP_FIELDS = {"stage", "world", "backend", "batch_per_rank", "global_batch", "T", "params", "alone_ms",
                     "step_ms", "seq_per_s_1", "seq_per_s", "efficiency", "exposed_allreduce_ms",
                     "exposed_fraction", "grad_bytes", "buckets", "reducer_allreduce_ms", "reducer_busbw_gbps",
                     "raw_allreduce_ms", "raw_busbw_gbps"}


def scaling_dp(ranks):
    command = [str(CHIMERA_BIN), "bench", "scaling-dp", *map(str, COMMON), "--batch-sizes", "2", "--lengths", "4",
               "--queries", "2"]
    if ranks > 1:
        command = [MPIRUN, *MPI_FLAGS, "-np", str(ranks), *command]
    r = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr + r.stdout
    records = json.loads(r.stdout)  # one report: only rank 0 prints
    assert [rec["stage"] for rec in records] == ["teacher", "student"]
    for rec in records:
        assert SCALING_DP_FIELDS <= set(rec), SCALING_DP_FIELDS - set(rec)
        assert rec["world"] == ranks and rec["global_batch"] == 2 * ranks
        # Every trainable parameter's fp32 gradient is all-reduced once per step.
        assert rec["grad_bytes"] == 4 * rec["params"] and rec["buckets"] >= 1
        assert rec["alone_ms"] > 0 and rec["step_ms"] > 0
        assert rec["efficiency"] == pytest.approx(rec["seq_per_s"] / (ranks * rec["seq_per_s_1"]), rel=1e-4)
        assert rec["exposed_fraction"] == pytest.approx(rec["exposed_allreduce_ms"] / rec["step_ms"], rel=1e-4)
    return records


def test_scaling_dp_one_rank_has_no_bus_traffic():
    for rec in scaling_dp(1):
        assert rec["backend"] == "local"
        assert rec["reducer_busbw_gbps"] == 0 and rec["raw_busbw_gbps"] == 0  # 2 (G - 1) / G = 0


@pytest.mark.skipif(MPIRUN is None, reason="mpirun not installed")
def test_scaling_dp_two_ranks_under_mpirun():
    for rec in scaling_dp(2):
        assert rec["backend"] == "mpi"
        assert rec["reducer_busbw_gbps"] > 0 and rec["raw_busbw_gbps"] > 0
        # bus bandwidth = bytes * 2 (G - 1) / G / time, here G = 2
        assert rec["raw_busbw_gbps"] == pytest.approx(rec["grad_bytes"] / (rec["raw_allreduce_ms"] * 1e-3) / 1e9,
                                                      rel=1e-3)


def test_a_case_failing_part_way_prints_what_it_measured_and_the_error(tmp_path):
    """The reference runs after our measurement: with a missing interpreter the case fails there,
    and our records still come out before the one-line error and the non-zero exit. The
    reference's scratch files (resolved config, log) are removed even so."""
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    env = dict(os.environ, CHIMERA_PYTHON=str(tmp_path / "no-such-python"), TMPDIR=str(scratch))
    r = run_chimera("bench", "teacher-train", *COMMON, "--batch-sizes", "2", "--lengths", "4", "--queries", "2",
                    "--reference", env=env, timeout=300)
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    # The phase line (so a bench cut short by a timeout says where it was), then the one-line error.
    assert lines[:-1] == ["bench: teacher-train: ours measured; the PyTorch reference runs now (eager)"], r.stderr
    assert "no-such-python" in lines[-1], r.stderr
    (record,) = json.loads(r.stdout)
    assert record["case"] == "teacher-train" and record["median_ms"] > 0
    assert list(scratch.iterdir()) == []


def test_reference_refuses_other_cases():
    r = run_chimera("bench", "scaling", "--config", TINY, "--device", "cpu", "--reference")
    assert r.returncode == 2 and "--reference" in r.stderr


def test_loader_counts_every_byte_of_the_teachers_batches(tmp_path):
    """`bench loader` times the teacher's loader on data.train. With T fixed (min_len = max_len =
    20) a tiny sequence is 20 frames of 28 x 28 x 3 bytes, 20 x 7 odometry and 20 x 7 pose floats,
    and 4 query images: 57 568 bytes, so MB/s over sequences/s must be that."""
    train = tmp_path / "train.h5"
    r = run_chimera("simulate", "--config", TINY, "data.split=train", f"data.out={train}", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    records = bench("loader", f"data.train={train}", "train.min_len=20", "train.max_len=20")
    assert {rec["threads"] for rec in records} >= {1}  # 1, 2, 4 ... cores, and data.loader_threads
    for rec in records:
        assert rec["case"] == "loader" and rec["device"] == "cpu" and rec["median_ms"] > 0
        assert rec["batch"] == 4 and rec["min_len"] == rec["max_len"] == 20
        # The JSON has 6 significant digits.
        assert rec["frames_per_s"] / rec["seq_per_s"] == pytest.approx(20, rel=2e-5)
        per_sequence = 20 * (28 * 28 * 3 + 2 * 7 * 4) + 4 * 28 * 28 * 3
        assert rec["MB_per_s"] * 1e6 / rec["seq_per_s"] == pytest.approx(per_sequence, rel=2e-5)


def test_loader_names_a_missing_train_file(tmp_path):
    r = run_chimera("bench", "loader", "--config", TINY, f"data.train={tmp_path}/none.h5", "--json")
    assert r.returncode != 0
    assert f"data.train: {tmp_path}/none.h5 does not exist" in r.stderr
