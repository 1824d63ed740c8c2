#!/usr/bin/env python3
"""PyTorch-eager reference for `chimera bench CASE --reference` (cases student-step,
teacher-train, student-train), and parameter counts of the reference models.

The models are chimera_ref.py (same architecture, sizes and parameter names as models/); the
sizes come from the resolved Chimera config (--config, YAML, read with pyyaml); the inputs,
steps and timing follow trainer/bench/bench_<case>.cpp exactly:
  * timing: --warmup untimed runs, then --repeats runs each between torch.cuda.synchronize()
    calls; the median is reported; peak memory = torch.cuda.max_memory_allocated();
  * bf16 (train.bf16 on a CUDA device): for training torch.autocast("cuda", torch.bfloat16)
    over fp32 master weights, like trainer/autocast.h; for student-step the served model's
    weights in bf16 (ref.prepare_for_inference), like the C++ inference copy;
  * --compile adds the torch.compile twin of each case (records with variant "compile...").
Prints (and writes to --out) a JSON list of flat records: case, device, dtype, batch, T, median_ms, ...

  python3 bench/reference/bench_reference.py --case student-step --config resolved.yaml --device cuda
  python3 bench/reference/bench_reference.py --count-params --config configs/tiny.yaml [--meta]
"""
import argparse
import json
import statistics
import sys
import time
from contextlib import nullcontext
from pathlib import Path

import torch
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
import chimera_ref as ref  # noqa: E402


def parse_ints(text):
    return [int(v) for v in text.split(",") if v.strip()] if text else []


def device_name(device):
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    return f"cpu ({torch.get_num_threads()} threads)"


class Bench:
    def __init__(self, args, cfg):
        self.args = args
        self.cfg = cfg
        self.device = torch.device(args.device)
        self.bf16 = bool(cfg.get("train", {}).get("bf16", True)) and self.device.type == "cuda"
        self.sizes = ref.ModelSizes.from_config(cfg)
        self.records = []

    def autocast(self):
        return torch.autocast("cuda", dtype=torch.bfloat16) if self.bf16 else nullcontext()

    def sync(self):
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)

    def reset_peak(self):
        if self.device.type == "cuda":
            self.sync()
            torch.cuda.empty_cache()
            torch.cuda.reset_peak_memory_stats(self.device)

    def peak(self):
        if self.device.type == "cuda":
            self.sync()
            return int(torch.cuda.max_memory_allocated(self.device))
        return 0

    def time_ms(self, fn):
        for _ in range(self.args.warmup):
            fn()
        samples = []
        for _ in range(self.args.repeats):
            self.sync()
            t0 = time.perf_counter()
            fn()
            self.sync()
            samples.append(1e3 * (time.perf_counter() - t0))
        return samples

    def record(self, case, **fields):
        r = {"case": case, "device": device_name(self.device), "dtype": "bf16-autocast" if self.bf16 else "float32",
             "repeats": self.args.repeats, "warmup": self.args.warmup, "implementation": "pytorch-eager",
             "torch": torch.__version__,
             "activation_checkpointing": self.cfg.get("train", {}).get("activation_checkpointing", "full")}
        r.update(fields)
        self.records.append(r)

    def build(self, cls, train):
        torch.manual_seed(0)
        model = cls(self.sizes).to(self.device)
        model.train(train)
        return model

    # ---- cases ---------------------------------------------------------------------------

    # The modules whose forward the training steps call: compiled one by one (the models are
    # driven through methods, so compiling the top module would change nothing).
    COMPILED_UNITS = (ref.ViT, ref.Kinaema, ref.HistoryTransformer, ref.PoseDecoder, ref.MimHead)

    def compiled_variants(self, make_eager):
        """[(name, model)]: the eager model, and with --compile its twin with every unit under
        torch.compile (default mode: what a user would try first for training)."""
        variants = [("eager", make_eager())]
        if self.args.compile:
            model = make_eager()
            for unit in model.modules():
                if isinstance(unit, self.COMPILED_UNITS):
                    unit.compile()
            variants.append(("compile", model))
        return variants

    def student_step(self):
        """One inference step as it would be served: weights in bf16 (no autocast), LayerScale
        folded, position embeddings resized once (ref.prepare_for_inference); with --compile
        also the whole step under torch.compile(mode="reduce-overhead") (CUDA graphs)."""
        o, dev = self.sizes, self.device
        dtype = torch.bfloat16 if self.bf16 else torch.float32
        student = self.build(ref.StudentModel, train=False)
        params = ref.count_parameters(student)  # the model's, before LayerScale is folded away
        ref.prepare_for_inference(student, dtype)

        def eager_step(memory, image, odometry, goals):
            memory = student.update(memory, student.obs_encoder(image, odometry))
            return memory, student.decode(memory, goals)

        variants = [("eager", eager_step)]
        if self.args.compile:
            compiled = torch.compile(eager_step, mode="reduce-overhead")

            def compiled_step(memory, image, odometry, goals):
                torch.compiler.cudagraph_mark_step_begin()
                memory, pose = compiled(memory, image, odometry, goals)
                return memory.clone(), pose  # the graph's output buffer is reused by the next replay

            variants.append(("compile-reduce-overhead", compiled_step))
        for name, run in variants:
            for b in parse_ints(self.args.batch_sizes) or [1, 32]:
                image = torch.randn(b, 3, o.image_size, o.image_size, device=dev, dtype=dtype)
                odometry = torch.randn(b, 7, device=dev, dtype=dtype)
                goals = torch.randn(b, 1, 3, o.image_size, o.image_size, device=dev, dtype=dtype)
                state = {"m": student.init_memory(b).to(dtype)}

                @torch.no_grad()
                def step():
                    state["m"], _ = run(state["m"], image, odometry, goals)

                self.reset_peak()
                samples = self.time_ms(step)
                self.record("student-step", variant=name, dtype=str(dtype).replace("torch.", ""), batch=b,
                            queries_per_step=1, image_size=o.image_size, params=params,
                            median_ms=statistics.median(samples), min_ms=min(samples), peak_mem_bytes=self.peak())

    def teacher_train(self):
        o, dev, q = self.sizes, self.device, self.args.queries
        batches = parse_ints(self.args.batch_sizes) or [int(self.cfg.get("train", {}).get("batch_size", 32))]
        for variant, teacher in self.compiled_variants(lambda: self.build(ref.TeacherModel, train=True)):
            for b in batches:
                for t in parse_ints(self.args.lengths) or [100, 200, 400]:
                    images = torch.randn(b, t, 3, o.image_size, o.image_size, device=dev)
                    odometry = torch.randn(b, t, 7, device=dev)
                    goals = torch.randn(b, q, 3, o.image_size, o.image_size, device=dev)
                    target = torch.randn(b, q, 12, device=dev)
                    valid = torch.ones(b, q, dtype=torch.bool, device=dev)
                    mask = teacher.mim_mask(goals)

                    def step():
                        teacher.zero_grad(set_to_none=True)
                        with self.autocast():
                            memory = teacher.memory(teacher.encode_frames(images, odometry))
                            rpe = ref.rpe_loss(teacher.decode(memory, goals).float(), target, valid)
                            mim = ref.mim_loss(teacher.mim(memory, goals, mask).float(), goals, mask, o.patch_size)
                            loss = rpe + mim
                        loss.backward()

                    self.reset_peak()
                    samples = self.time_ms(step)
                    med = statistics.median(samples)
                    self.record("teacher-train", variant=variant, batch=b, T=t, queries=q,
                                params=ref.count_parameters(teacher),
                                median_ms=med, min_ms=min(samples), seq_per_s=b / (med * 1e-3),
                                tokens_per_s=b * t / (med * 1e-3), peak_mem_bytes=self.peak())

    def student_train(self):
        o, dev, q = self.sizes, self.device, self.args.queries
        d = self.cfg.get("distill", {})
        n, weight, bptt = int(d.get("segments", 4)), float(d.get("weight", 0.001)), int(d.get("bptt", 0))
        batches = parse_ints(self.args.batch_sizes) or [int(self.cfg.get("train", {}).get("batch_size", 32))]
        for variant, student in self.compiled_variants(lambda: self.build(ref.StudentModel, train=True)):
            for b in batches:
                for t in parse_ints(self.args.lengths) or [200]:
                    total = t  # the paper's T: the whole sequence, cut into n segments as chimera distill does
                    images = torch.randn(b, total, 3, o.image_size, o.image_size, device=dev)
                    odometry = torch.randn(b, total, 7, device=dev)
                    goals = [torch.randn(b, q, 3, o.image_size, o.image_size, device=dev) for _ in range(n)]
                    poses = [torch.randn(b, q, 12, device=dev) for _ in range(n)]
                    valid = [torch.ones(b, q, dtype=torch.bool, device=dev) for _ in range(n)]
                    targets = torch.randn(n, b, o.slots, o.student_dim, device=dev)
                    ends = [-(-k * t // n) for k in range(1, n + 1)]  # ceil(k T / n), data/segment_plan.h
                    points = ends if bptt <= 0 else list(range(bptt, total, bptt)) + [total]
                    losses = {}

                    def step():
                        student.zero_grad(set_to_none=True)
                        loss_sum = torch.zeros((), device=dev)
                        memory, pending, next_end, start = student.init_memory(b), None, 0, 0
                        for end in points:
                            with self.autocast():
                                obs = student.encode_frames(images[:, start:end], odometry[:, start:end])
                                for s in range(start, end):
                                    memory = student.update(memory, obs[:, s - start])
                                    if next_end < len(ends) and s + 1 == ends[next_end]:
                                        pose = student.decode(memory, goals[next_end]).float()
                                        loss = ref.rpe_loss(pose, poses[next_end], valid[next_end])
                                        if weight > 0:
                                            loss = loss + weight * ref.distillation_loss(memory.float(), targets[next_end])
                                        loss_sum = loss_sum + loss.detach()
                                        pending = loss if pending is None else pending + loss
                                        next_end += 1
                            if pending is not None:
                                pending.backward()
                                pending = None
                            memory = memory.detach()
                            start = end
                        losses["loss"] = loss_sum

                    self.reset_peak()
                    samples = self.time_ms(step)
                    med = statistics.median(samples)
                    self.record("student-train", variant=variant, batch=b, T=t, segments=n, steps=total,
                                queries_per_segment=q,
                                bptt=bptt, params=ref.count_parameters(student), median_ms=med, min_ms=min(samples),
                                seq_per_s=b / (med * 1e-3), frames_per_s=b * total / (med * 1e-3),
                                peak_mem_bytes=self.peak(), loss=float(losses["loss"]))


def count_params(cfg, meta=True):
    sizes = ref.ModelSizes.from_config(cfg)
    with torch.device("meta") if meta else nullcontext():
        return {"student": ref.count_parameters(ref.StudentModel(sizes)),
                "teacher": ref.count_parameters(ref.TeacherModel(sizes))}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--case", choices=["student-step", "teacher-train", "student-train"])
    p.add_argument("--config", help="resolved Chimera config (YAML); empty = paper defaults")
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--queries", type=int, default=16)
    p.add_argument("--batch-sizes", default="")
    p.add_argument("--lengths", default="")
    p.add_argument("--compile", action="store_true",
                   help="also time torch.compile: the step (reduce-overhead) for student-step, the model for training")
    p.add_argument("--out", help="also write the JSON records here")
    p.add_argument("--count-params", action="store_true", help="print the reference models' parameter counts")
    p.add_argument("--no-meta", action="store_true", help="--count-params: build real tensors (not the meta device)")
    args = p.parse_args(argv)
    cfg = {}
    if args.config:
        cfg = yaml.safe_load(Path(args.config).read_text()) or {}
    if args.count_params:
        print(json.dumps(count_params(cfg, meta=not args.no_meta)))
        return 0
    if not args.case:
        p.error("--case is required (or --count-params)")
    bench = Bench(args, cfg)
    getattr(bench, args.case.replace("-", "_"))()
    text = json.dumps(bench.records, indent=1)
    if args.out:
        Path(args.out).write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
