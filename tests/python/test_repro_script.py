"""scripts/repro.sh (issue 13's pipeline) end to end at the tiny size on the CPU: simulate ->
calibrate -> teacher beside the History Transformer (length curriculum from calibrate's step
counts) -> teacher-check (against the prior, margin switched off here) -> cache -> Chimera at
two lambdas and Kinaema, and both at a second seed, side by side -> eval, then pack / unpack into a fresh root that resumes
instead of retraining. Numbers are not judged here (tiny, seconds of training): the wiring is."""
import json
import os
import re
import subprocess
import tarfile

import h5py
import yaml

from conftest import CHIMERA_BIN, SOURCE_DIR

SCRIPT = str(SOURCE_DIR / "scripts" / "repro.sh")
# Small enough for seconds: 6 training and 6 test episodes of 48 steps, eval at T = 16 and 48.
OVERRIDES = ("data.episodes=6 data.episode_length=48 data.alt_per_episode=12 train.min_len=8 train.max_len=32 "
             "distill.min_len=16 distill.max_len=32 train.batch_size=4 train.max_minutes=0 eval.seq_lens=[16,48] "
             "monitoring.enabled=false")


def repro(root, *stages, **env_extra):
    env = dict(os.environ, CHIMERA=str(CHIMERA_BIN), REPRO_CONFIG=str(SOURCE_DIR / "configs" / "tiny.yaml"),
               REPRO_ROOT=str(root), REPRO_OVERRIDES=OVERRIDES, REPRO_CALIBRATE_STEPS="6",
               REPRO_CALIBRATE_STUDENTS="2", REPRO_TEACHER_S="3", REPRO_STUDENT_S="2")
    env.update(env_extra)
    return subprocess.run(["bash", SCRIPT, *stages], env=env, capture_output=True, text=True, timeout=900)


def steps_env(root):
    return dict(re.findall(r"^(\w+)=(\d+)$", (root / "steps.env").read_text(), re.M))


def test_repro_pipeline_runs_every_stage_and_resumes_from_a_pack(tmp_path):
    root = tmp_path / "repro"
    # A tiny teacher trained for seconds is at the prior: a margin of -100 points lets any pass.
    r = repro(root, "data", "encoder", "calibrate", "teacher+history", "teacher-check", "cache",
              "chimera+chimera@0.01+kinaema+chimera.s3+kinaema.s3",
              "eval", "eval-train-motion", "pack", tmp_path / "packed", REPRO_TEACHER_MARGIN="-100",
              REPRO_STUDENT_BATCH="2", REPRO_STUDENT_S="8",  # a few steps even at 1 seq/s (a loaded CI machine)
              REPRO_ENCODER_STEPS="2")
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    # The check evaluated the teacher on held-out val scenes at the student's longest T.
    check = json.loads((root / "teacher-check" / "results.json").read_text())
    assert [m["name"] for m in check["models"]] == ["LBHT (teacher)"], check["models"]
    assert [row["seq_len"] for row in check["models"][0]["table"]] == [32]
    # ... under Table 1's protocol: the test-shift motion, as the test split has it.
    for split in ("val", "test"):
        with h5py.File(root / "data" / f"{split}.h5", "r") as f:
            assert (f.attrs["forward_m"], f.attrs["turn_deg"]) == (0.25, 10.0), split
    with h5py.File(root / "data" / "train.h5", "r") as f:
        assert (f.attrs["forward_m"], f.attrs["turn_deg"]) == (0.10, 5.0)

    steps = {k: int(v) for k, v in steps_env(root).items()}
    assert steps["TEACHER_STEPS"] > 0 and steps["STUDENT_STEPS"] > 0, steps
    # The curriculum fractions (0.3 hold, 0.4 ramp) of the calibrated teacher steps.
    assert steps["TEACHER_HOLD_STEPS"] == int(steps["TEACHER_STEPS"] * 0.3), steps
    assert steps["TEACHER_RAMP_STEPS"] == max(1, int(steps["TEACHER_STEPS"] * 0.4)), steps
    teacher_config = yaml.safe_load((root / "teacher" / "config.yaml").read_text())["train"]
    assert teacher_config["steps"] == steps["TEACHER_STEPS"]
    assert teacher_config["length_hold_steps"] == steps["TEACHER_HOLD_STEPS"]
    assert teacher_config["length_ramp_steps"] == steps["TEACHER_RAMP_STEPS"]
    # The pre-trained encoder seeds every later training stage's ViTs.
    assert (root / "encoder" / "encoder.pt").is_file()
    for run in ("teacher", "history", "chimera", "kinaema"):
        run_config = yaml.safe_load((root / run / "config.yaml").read_text())
        assert run_config["model"]["encoder"]["weights"] == str(root / "encoder" / "encoder.pt"), run
    history_config = yaml.safe_load((root / "history" / "config.yaml").read_text())
    assert history_config["model"]["teacher"]["bottleneck"] is False
    for key in ("steps", "length_hold_steps", "length_ramp_steps", "min_len", "max_len"):  # the teacher's schedule
        assert history_config["train"][key] == teacher_config[key], key
    # Three timed rates, recorded so that another root can reuse them.
    rates = re.search(r'^REPRO_CALIBRATED_RATES="([\d.e+ ]+)"$', (root / "steps.env").read_text(), re.M)
    assert rates and len(rates.group(1).split()) == 3, (root / "steps.env").read_text()
    # The students train at their own batch (the teacher at the overrides' 4), as calibrate timed them.
    assert steps["STUDENT_BATCH"] == 2 and teacher_config["batch_size"] == 4
    for run in ("chimera", "chimera-lambda-0.01", "kinaema", "chimera-seed-3", "kinaema-seed-3"):
        assert yaml.safe_load((root / run / "config.yaml").read_text())["train"]["batch_size"] == 2, run
    assert "slowest student (batch 2)" in (root / "steps.env").read_text()
    kinaema_config = yaml.safe_load((root / "kinaema" / "config.yaml").read_text())
    assert kinaema_config["distill"]["weight"] == 0 and kinaema_config["train"]["steps"] == steps["STUDENT_STEPS"]
    swept = yaml.safe_load((root / "chimera-lambda-0.01" / "config.yaml").read_text())
    assert swept["distill"]["weight"] == 0.01 and swept["train"]["steps"] == steps["STUDENT_STEPS"]
    assert yaml.safe_load((root / "chimera" / "config.yaml").read_text())["distill"]["weight"] == 0.001
    # A second seed: the same student in a folder of its own, only train.seed changed.
    for run, weight in (("chimera", 0.001), ("kinaema", 0)):
        plain = yaml.safe_load((root / run / "config.yaml").read_text())
        seeded = yaml.safe_load((root / f"{run}-seed-3" / "config.yaml").read_text())
        assert seeded["train"]["seed"] == 3 and plain["train"]["seed"] != 3, (plain["train"], seeded["train"])
        assert seeded["distill"]["weight"] == weight and seeded["train"]["steps"] == steps["STUDENT_STEPS"]
        assert {**seeded["train"], "seed": plain["train"]["seed"]} == plain["train"]

    results = json.loads((root / "eval" / "results.json").read_text())
    models = results["models"]
    # Every Chimera and Kinaema run is evaluated, told apart by its folder.
    assert [m["name"] for m in models] == ["LBHT (teacher)", "History Transformer", "Chimera (ours) [chimera]",
                                           "Chimera (ours) [chimera-seed-3]", "Chimera (ours) [chimera-lambda-0.01]",
                                           "Kinaema [kinaema]", "Kinaema [kinaema-seed-3]"], models
    for model in models:
        assert [row["seq_len"] for row in model["table"]] == [16, 48], model["table"]
    assert (root / "eval" / "report.md").read_text().count("|") > 10
    # Beside the report: every model against the prior, each Chimera run against Kinaema and the
    # teacher (markdown tables, one row per length and threshold).
    prior = (root / "eval" / "prior_baseline.md").read_text()
    for name in ("LBHT (teacher)", "History Transformer", "[chimera-lambda-0.01]", "[kinaema-seed-3]"):
        assert name in prior, prior
    # Each Chimera run against the Kinaema run of its own seed (the plain one when it has none).
    pairs = [("chimera", "kinaema"), ("chimera-lambda-0.01", "kinaema"), ("chimera-seed-3", "kinaema-seed-3")]
    for out in ("eval", "eval-train-motion"):
        for run, kinaema in pairs:
            for other, other_name in ((kinaema, f"[{kinaema}]"), ("teacher", "LBHT (teacher)")):
                compared = (root / out / f"compare-{run}-vs-{other}.md").read_text()
                assert f"[{run}]" in compared and other_name in compared and compared.count("\n|") >= 6, compared
        assert not (root / out / "compare-chimera-seed-3-vs-kinaema.md").exists()
    # The training-motion eval: held-out val scenes of the test's size (the overrides' 6 x 48 here).
    train_motion = json.loads((root / "eval-train-motion" / "results.json").read_text())
    assert [m["name"] for m in train_motion["models"]] == [m["name"] for m in models]
    assert "**val** split" in (root / "eval-train-motion" / "report.md").read_text()
    assert "simulate: 6 val episodes x 48 steps" in (root / "logs" / "simulate-val-long.log").read_text()

    # Every run moves as one tar of < 16 MB; a fresh root unpacks them and resumes: the
    # teacher is already at its last step and trains no further.
    for run in ("encoder", "teacher", "history", "chimera", "chimera-lambda-0.01", "kinaema", "meta"):
        tar = tmp_path / "packed" / f"repro-{run}.tar"
        assert 0 < tar.stat().st_size < 16 * 2**20, tar
    with tarfile.open(tmp_path / "packed" / "repro-meta.tar") as meta:
        assert "teacher-check/results.json" in meta.getnames()
        assert "eval/compare-chimera-vs-kinaema.md" in meta.getnames()
        assert "eval-train-motion/prior_baseline.md" in meta.getnames()
        for out in ("eval", "eval-train-motion"):
            assert f"{out}/predictions.h5" not in meta.getnames()  # in tars of their own
    for out in ("eval", "eval-train-motion"):
        with tarfile.open(tmp_path / "packed" / f"repro-{out}-predictions.tar") as predictions:
            assert predictions.getnames() == [f"{out}/predictions.h5"]
    fresh = tmp_path / "fresh"
    r = repro(fresh, "unpack", tmp_path / "packed", "data", "teacher", "kinaema")
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    log = (fresh / "logs" / "teacher.log").read_text()
    assert f"resumed from {fresh}/teacher/checkpoints/step-{steps['TEACHER_STEPS']:06d}" in log, log[-2000:]
    # The student batch comes with the unpacked steps.env (no REPRO_STUDENT_BATCH given here).
    assert "train.batch_size=2" in r.stdout.split("repro: kinaema:")[1].splitlines()[0], r.stdout
    log = (fresh / "logs" / "kinaema.log").read_text()
    assert f"resumed from {fresh}/kinaema/checkpoints/step-{steps['STUDENT_STEPS']:06d}" in log, log[-2000:]

    # No model leads the prior by 100 points: the check fails, names what failed, and the
    # stages after it do not run.
    r = repro(fresh, "teacher-check", "cache", REPRO_TEACHER_MARGIN="100")
    assert r.returncode != 0, r.stdout[-3000:]
    assert "the teacher is not 100 points above the prior at T = 32" in r.stderr, r.stderr
    assert "repro: cache:" not in r.stdout, r.stdout
    check_log = (fresh / "logs" / "teacher-check.log").read_text()
    assert "LBHT (teacher) at T = 32:" in check_log and "not more than 100 points above" in check_log, check_log


def test_a_seed_stage_needs_a_student_and_a_number(tmp_path):
    for stage in ("kinaema.sx", "teacher.s2", "chimera.s"):
        r = repro(tmp_path / "root", stage)
        assert r.returncode == 2, (stage, r.stdout, r.stderr)
        assert f"repro: stage {stage}: STUDENT.sN needs a student stage" in r.stderr, r.stderr
    assert not (tmp_path / "root" / "kinaema-seed-x").exists()


def test_calibrate_counts_teacher_steps_at_the_curriculum_mean_length(tmp_path):
    """By hand, tiny sizes (batch 4, teacher T in [8, 32]), 3 s for the teacher, 2 s per student:
    100 seq/s over the whole range (mean T 20) and 200 at T = 8 make 1/200 s + (20 - 8) x slope
    = 1/100 s, slope 1/2400 s per frame. The curriculum (hold 0.3, ramp 0.4) has mean T
    8 + 24 x (0.4 / 4 + 0.3 / 2) = 14: 1/200 + 6/2400 = 0.0075 s per sequence, 3 / (4 x 0.0075)
    = 100 steps; without the curriculum it would be 3 / (4 x 0.01) = 75. Students: 50 x 2 / 4 = 25."""
    root = tmp_path / "given"
    r = repro(root, "calibrate", REPRO_CALIBRATED_RATES="100 200 50")
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert steps_env(root) == {"TEACHER_STEPS": "100", "STUDENT_STEPS": "25", "STUDENT_BATCH": "4",
                               "TEACHER_HOLD_STEPS": "30", "TEACHER_RAMP_STEPS": "40"}
    assert "mean T over the curriculum 14.0 (20.0 without it)" in (root / "steps.env").read_text()
    # Short sequences no faster (launch-bound): no gain is counted, 3 / (4 x 0.01) = 75.
    r = repro(tmp_path / "flat", "calibrate", REPRO_CALIBRATED_RATES="100 90 50")
    assert r.returncode == 0 and steps_env(tmp_path / "flat")["TEACHER_STEPS"] == "75", r.stdout + r.stderr
    # Students at batch 8: 50 seq/s x 2 s / 8 = 12 steps (the teacher's count is unchanged); a
    # later chunk given another student batch is refused before it trains.
    r = repro(tmp_path / "b8", "calibrate", REPRO_CALIBRATED_RATES="100 200 50", REPRO_STUDENT_BATCH="8")
    assert r.returncode == 0, r.stdout + r.stderr
    assert {k: steps_env(tmp_path / "b8")[k] for k in ("TEACHER_STEPS", "STUDENT_STEPS", "STUDENT_BATCH")} == {
        "TEACHER_STEPS": "100", "STUDENT_STEPS": "12", "STUDENT_BATCH": "8"}
    r = repro(tmp_path / "b8", "kinaema", REPRO_STUDENT_BATCH="16")
    assert r.returncode == 2 and "REPRO_STUDENT_BATCH=16, but" in r.stderr and "at batch 8" in r.stderr, r.stderr
    assert not (tmp_path / "b8" / "kinaema").exists()
    # Too little time for one step is refused (0 would mean train.epochs to the trainer).
    r = repro(tmp_path / "short", "calibrate", REPRO_CALIBRATED_RATES="100 200 1", REPRO_STUDENT_BATCH="8")
    assert r.returncode != 0 and "100 teacher and 0 student steps" in r.stderr, r.stdout + r.stderr
    assert not (tmp_path / "short" / "steps.env").exists()
    r = repro(tmp_path / "bad", "calibrate", REPRO_CALIBRATED_RATES="100 0")
    assert r.returncode != 0 and "need three rates > 0" in r.stderr, r.stdout + r.stderr
    assert not (tmp_path / "bad" / "steps.env").exists()


def test_baseline_stages_train_the_student_with_that_memory_on_rpe_alone(tmp_path):
    """Table 1's recurrent baselines: one stage per memory kind, each the student with that memory
    (sized by the config's model.student.KIND section), distill.weight 0 like Kinaema, side by side
    on the calibrated schedule, all evaluated under their own names."""
    root = tmp_path / "repro"
    kinds = ("gru", "lru", "xlstm", "moog", "ema")
    r = repro(root, "data", "calibrate", "+".join(kinds), "eval", REPRO_CALIBRATED_RATES="100 200 4",
              REPRO_STUDENT_BATCH="2")
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    steps = int(steps_env(root)["STUDENT_STEPS"])  # 4 seq/s x 2 s / 2 = 4
    assert steps == 4, steps_env(root)
    tiny = yaml.safe_load((SOURCE_DIR / "configs" / "tiny.yaml").read_text())["model"]["student"]
    for kind in kinds:
        config = yaml.safe_load((root / kind / "config.yaml").read_text())
        student = config["model"]["student"]
        assert student["kind"] == kind and student[kind] == {**student[kind], **tiny[kind]}, (kind, student)
        assert config["distill"]["weight"] == 0 and config["train"]["steps"] == steps, kind
        assert (root / kind / "checkpoints" / f"step-{steps:06d}").is_dir(), kind
    names = [m["name"] for m in json.loads((root / "eval" / "results.json").read_text())["models"]]
    assert sorted(names) == ["EMA", "GRU", "LRU", "MooG", "xLSTM"], names


def test_every_repro_run_fits_a_committable_checkpoint():
    """configs/repro-h100.yaml promises checkpoints (weights + two AdamW moments, float32) under the
    16 MB that a result may commit, for the teacher and every Table 1 student kind."""
    config = str(SOURCE_DIR / "configs" / "repro-h100.yaml")
    for kind in ("kinaema", "gru", "lru", "xlstm", "moog", "ema"):
        info = subprocess.run([str(CHIMERA_BIN), "info", "--config", config, f"model.student.kind={kind}"],
                              capture_output=True, text=True, timeout=120)
        assert info.returncode == 0, info.stderr
        totals = [int(n) for n in re.findall(r"^  total\s+(\d+)", info.stdout, re.M)]
        assert len(totals) == 2, info.stdout  # student, teacher
        for params in totals:
            assert 3 * 4 * params < 15 * 2**20, (kind, params)


def test_student_overrides_reach_the_students_only(tmp_path):
    """REPRO_STUDENT_OVERRIDES (the students' own learning rate, as the paper trains them) goes to
    the student stages after REPRO_OVERRIDES, and not to the teacher."""
    root = tmp_path / "repro"
    r = repro(root, "data", "calibrate", "teacher", "kinaema", REPRO_CALIBRATED_RATES="100 200 4",
              REPRO_STUDENT_BATCH="2", REPRO_TEACHER_S="0.5", REPRO_STUDENT_OVERRIDES="optim.lr=0.00042")
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    student = yaml.safe_load((root / "kinaema" / "config.yaml").read_text())
    teacher = yaml.safe_load((root / "teacher" / "config.yaml").read_text())
    assert student["optim"]["lr"] == 0.00042
    assert teacher["optim"]["lr"] != 0.00042
