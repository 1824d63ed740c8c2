"""The CLI's config handling: `chimera config print` shows the resolved config,
and every bad input gives one clear line naming the key or file, exit code 2,
and writes nothing."""
import os

import pytest
import yaml


def test_paper_student_prints_the_papers_numbers(chimera, configs):
    result = chimera("config", "print", "--config", configs / "paper-student.yaml")
    assert result.returncode == 0, result.stderr
    config = yaml.safe_load(result.stdout)
    student = config["model"]["student"]
    assert (student["slots"], student["dim"], student["layers"], student["heads"], student["gru_layers"]) == (
        20, 3072, 3, 24, 3)
    distill = config["distill"]
    assert (distill["segments"], distill["weight"], distill["min_len"], distill["max_len"]) == (4, 0.001, 50, 200)
    optim = config["optim"]
    assert (optim["lr"], optim["beta1"], optim["beta2"], optim["eps"], optim["weight_decay"]) == (
        1.5e-4, 0.9, 0.99, 1e-15, 0.05)
    encoder = config["model"]["encoder"]
    assert (encoder["embed_dim"], encoder["depth"], encoder["heads"], encoder["patch_size"]) == (384, 12, 6, 14)


def test_paper_teacher_prints_the_papers_numbers(chimera, configs):
    result = chimera("config", "print", "--config", configs / "paper-teacher.yaml")
    assert result.returncode == 0, result.stderr
    teacher = yaml.safe_load(result.stdout)["model"]["teacher"]
    assert (teacher["tokens"], teacher["dim"], teacher["layers"], teacher["heads"], teacher["causal"]) == (
        20, 3072, 7, 24, False)


def test_printed_config_reads_back_identically(chimera, configs, tmp_path):
    first = chimera("config", "print", "--config", configs / "tiny.yaml", "optim.lr=3e-4", "eval.seq_lens=[5, 7]")
    assert first.returncode == 0, first.stderr
    resolved = tmp_path / "resolved.yaml"
    resolved.write_text(first.stdout)
    second = chimera("config", "print", "--config", resolved)
    assert second.returncode == 0, second.stderr
    assert second.stdout == first.stdout
    assert yaml.safe_load(first.stdout)["optim"]["lr"] == 3e-4


def test_overrides_apply_in_order(chimera, configs):
    result = chimera("config", "print", "--config", configs / "tiny.yaml", "train.seed=1", "train.seed=7")
    assert yaml.safe_load(result.stdout)["train"]["seed"] == 7


@pytest.mark.parametrize(
    "args, expected",
    [
        (["--config", "no/such/file.yaml"], ["no/such/file.yaml", "cannot open"]),
        (["model.student.layerz=3"], ["model.student.layerz", "did you mean 'model.student.layers'"]),
        (["optim.lr=abc"], ["optim.lr", "expected a number", "abc"]),
        (["model.student.heads=0"], ["model.student.heads", "must be > 0"]),
        (["model.student.heads=5"], ["model.student.heads", "must divide"]),
        (["foo"], ["malformed override 'foo'"]),
        (["distill.teacher=oracle"], ["distill.teacher", "cache|live"]),
        (["train.activation_checkpointing=some"], ["train.activation_checkpointing", "none|encoder|full"]),
        (["train.recompute_chunk=0"], ["train.recompute_chunk", "must be > 0"]),
        (["eval.seq_lens=3"], ["eval.seq_lens", "list"]),
        (["model.student=3"], ["model.student", "mapping"]),
        (["distill.segments=60"], ["distill.segments", "distill.min_len"]),
        (["train.length_hold_steps=100"], ["train.length_hold_steps", "train.length_ramp_steps > 0"]),
        (["optim.lr=.inf"], ["optim.lr", "expected a finite number", ".inf"]),
        (["data.odometry_error.scale_std=.nan"], ["data.odometry_error.scale_std", "finite number"]),
        (["train.batch_size=[1]"], ["train.batch_size", "expected an integer, got a list"]),
        (["--config", "."], [".: is a directory, not a config file"]),
        (["model.teacher.timestep_index=relative"], ["model.teacher.timestep_index", "absolute|age"]),
        (["train.odometry_dropout=1"], ["train.odometry_dropout", "[0, 1)"]),
        (["train.translation_scale_max=0.5"], ["train.translation_scale_max", ">= 1"]),
        (["cache.stride=60"], ["cache.stride", "no sequence length", "distill.segments"]),
        (["distill.memory_map=affine"], ["distill.memory_map", "auto|linear"]),
        (["distill.rpe_reduction=max"], ["distill.rpe_reduction", "mean|sum"]),
        (["train.batch_size="], ["train.batch_size", "expected an integer, got an empty value"]),
        (["data.loader_threads=100000"], ["data.loader_threads", "[1, 256]"]),
        (["validation.metric=auc"], ["validation.metric", "rpe_loss|accuracy"]),
        (["validation.patience=3"], ["validation.patience", "validation.every_steps > 0"]),
    ],
)
def test_bad_input_is_one_clear_line_and_exit_2(chimera, tmp_path, args, expected):
    # Run a command that would write (train-teacher) from an empty directory:
    # a config error must stop it before anything is written.
    result = chimera("train-teacher", *args, cwd=tmp_path)
    assert result.returncode == 2, (result.returncode, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    for text in expected:
        assert text in lines[0], lines[0]
    assert os.listdir(tmp_path) == []


def test_yaml_syntax_error_names_file_and_line(chimera, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("train:\n  seed: 1\n  out: [unclosed\n")
    result = chimera("config", "print", "--config", bad)
    assert result.returncode == 2
    assert f"{bad}:" in result.stderr and "YAML syntax error" in result.stderr
    line = int(result.stderr.split(f"{bad}:")[1].split(":")[0])
    assert line in (3, 4)


def test_a_key_set_twice_in_a_file_is_refused_naming_both_lines(chimera, tmp_path):
    bad = tmp_path / "twice.yaml"
    bad.write_text("train:\n  steps: 3\n  seed: 1\n  steps: 4\n")
    result = chimera("config", "print", "--config", bad)
    assert result.returncode == 2
    assert f"{bad}:4: train.steps is set twice (first at line 2)" in result.stderr, result.stderr


def test_an_empty_config_warns_and_keeps_the_defaults(chimera, tmp_path):
    empty = tmp_path / "empty.yaml"
    empty.write_text("# only a comment\n")
    result = chimera("config", "print", "--config", empty)
    assert result.returncode == 0
    assert f"{empty} holds no settings: every key keeps its default" in result.stderr
    assert result.stdout == chimera("config", "print").stdout


def test_an_empty_string_value_is_the_empty_string(chimera, configs):
    result = chimera("config", "print", "--config", configs / "tiny.yaml", "checkpoint.resume=auto", "checkpoint.resume=")
    assert result.returncode == 0, result.stderr
    assert yaml.safe_load(result.stdout)["checkpoint"]["resume"] == ""


def test_unknown_key_in_file_names_file_line_and_dotted_key(chimera, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("model:\n  teacher:\n    layers: 7\n    headz: 24\n")
    result = chimera("config", "print", "--config", bad)
    assert result.returncode == 2
    assert f"{bad}:4: unknown key 'model.teacher.headz' (did you mean 'model.teacher.heads'?)" in result.stderr


def test_unknown_subcommand_and_help(chimera):
    assert chimera("frobnicate").returncode == 2
    help_text = chimera("--help")
    assert help_text.returncode == 0
    for command in ["simulate", "train-teacher", "build-cache", "distill", "eval", "quickstart", "bench", "info",
                    "checkpoint", "cache", "config"]:
        assert command in help_text.stdout
    sub_help = chimera("distill", "--help")
    assert sub_help.returncode == 0 and "--config" in sub_help.stdout and "KEY=VALUE" in sub_help.stdout


def test_config_keys_lists_every_section(chimera):
    result = chimera("config", "keys")
    assert result.returncode == 0
    for key in ["data.episodes", "model.student.heads", "distill.weight", "optim.lr", "checkpoint.keep",
                "distributed.timeout_s", "monitoring.port", "eval.seq_lens", "cache.stride", "train.max_len",
                "validation.every_steps", "validation.patience"]:
        assert key + " (" in result.stdout
