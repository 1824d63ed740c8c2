"""scripts/teacher_ablation.sh at the tiny size on the CPU: two teacher variants side by side,
each a repro root of its own with its keys, the same step schedule, one data set per distinct
set of data.* keys, their evaluations against the prior collected in one summary, each variant
packed into one tar without episode files; a bad variants file is refused naming it."""
import json
import os
import subprocess
import tarfile

import h5py
import yaml

from conftest import CHIMERA_BIN, SOURCE_DIR
from test_repro_script import OVERRIDES

SCRIPT = str(SOURCE_DIR / "scripts" / "teacher_ablation.sh")


def ablation(variants, root, *stages, **env_extra):
    env = dict(os.environ, CHIMERA=str(CHIMERA_BIN), REPRO_CONFIG=str(SOURCE_DIR / "configs" / "tiny.yaml"),
               REPRO_OVERRIDES=OVERRIDES, ABLATION_STEPS="4", **env_extra)
    return subprocess.run(["bash", SCRIPT, str(variants), str(root), *map(str, stages)], env=env,
                          capture_output=True, text=True, timeout=600)


def test_two_variants_train_side_by_side_and_are_summarised(tmp_path):
    variants = tmp_path / "variants.txt"
    variants.write_text("# a comment line\n"
                        "plain model.teacher.timestep_index=absolute\n"
                        "noisy data.odometry_error.trans_per_m=0.05 model.teacher.timestep_index=age"
                        " train.timestep_offset_max=20\n")
    root = tmp_path / "abl"
    r = ablation(variants, root, "data", "teacher", "eval", "pack", tmp_path / "packed")
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    # Each variant trained with its own keys, on the schedule ABLATION_STEPS gives every one.
    for name, index, offsets in (("plain", "absolute", 0), ("noisy", "age", 20)):
        config = yaml.safe_load((root / name / "teacher" / "config.yaml").read_text())
        assert config["model"]["teacher"]["timestep_index"] == index
        assert config["train"]["timestep_offset_max"] == offsets
        assert config["train"]["steps"] == 4
        assert (root / name / "steps.env").read_text().startswith("TEACHER_STEPS=4\n")
    # Different data keys, different data: the noisy variant's odometry is an estimate.
    assert os.readlink(root / "plain" / "data") != os.readlink(root / "noisy" / "data")
    with h5py.File(root / "noisy" / "data" / "train.h5") as f:
        assert json.loads(f.attrs["manifest"])["odometry_error"]["trans_per_m"] == 0.05
    summary = (root / "summary-eval.md").read_text()
    assert "## plain (eval)" in summary and "## noisy (eval)" in summary
    assert summary.count("| LBHT (teacher) |") == 4, summary  # two variants x T = 16, 48
    for name in ("plain", "noisy"):
        with tarfile.open(tmp_path / "packed" / f"{name}.tar.gz") as packed:
            names = packed.getnames()
        assert f"{name}/teacher/config.yaml" in names and f"{name}/eval/prior_baseline.md" in names
        assert not any(n.endswith(".h5") for n in names), names


def test_variants_sharing_their_data_keys_share_one_data_set(tmp_path):
    variants = tmp_path / "variants.txt"
    variants.write_text("a train.timestep_offset_max=5\nb train.timestep_offset_max=9\n")
    r = ablation(variants, tmp_path / "abl", "data")
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert os.readlink(tmp_path / "abl" / "a" / "data") == os.readlink(tmp_path / "abl" / "b" / "data")
    assert r.stdout.count("repro: simulate-train finished") == 1, r.stdout  # simulated once


def test_a_bad_variants_file_is_refused_naming_it(tmp_path):
    missing = ablation(tmp_path / "none.txt", tmp_path / "abl", "data")
    assert missing.returncode == 2 and "none.txt" in missing.stderr, missing.stderr
    bad = tmp_path / "bad.txt"
    bad.write_text("no/slash allowed\n")
    r = ablation(bad, tmp_path / "abl", "data")
    assert r.returncode == 2 and "bad.txt" in r.stderr and "no/slash" in r.stderr, r.stderr


def test_a_chain_stage_pretrains_only_the_variants_that_ask_for_an_encoder(tmp_path):
    """"encoder,teacher" runs per variant in its own process; REPRO_ENCODER_STEPS=0 on a line skips
    that variant's pre-training, so its teacher starts from random weights while the other's loads
    the encoder it pre-trained."""
    variants = tmp_path / "variants.txt"
    variants.write_text("scratch REPRO_ENCODER_STEPS=0 train.timestep_offset_max=5\n"
                        "pretrained REPRO_ENCODER_STEPS=2 train.timestep_offset_max=5\n")
    root = tmp_path / "abl"
    r = ablation(variants, root, "data", "encoder,teacher")
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "repro: encoder: skipped (REPRO_ENCODER_STEPS=0)" in r.stdout, r.stdout
    assert not (root / "scratch" / "encoder").exists()
    assert (root / "pretrained" / "encoder" / "encoder.pt").is_file()
    configs = {name: yaml.safe_load((root / name / "teacher" / "config.yaml").read_text()) for name in
               ("scratch", "pretrained")}
    assert configs["scratch"]["model"]["encoder"]["weights"] in ("", None)
    assert configs["pretrained"]["model"]["encoder"]["weights"] == str(root / "pretrained" / "encoder" / "encoder.pt")
    # the REPRO_* word is environment, not a config key
    assert "REPRO_ENCODER_STEPS" not in (root / "scratch" / "teacher" / "config.yaml").read_text()
