"""The alternative student memories (issue 14) through the CLI, on configs/tiny.yaml:
`chimera info` reports each kind's memory size, an unknown kind is a one-line config error,
a non-distillable kind (gru) trains with L_RPE only even though distill.weight > 0 (without
touching the teacher), resuming it as another kind fails naming both kinds, and `chimera eval`
lists the memory size of a mix of kinds."""
import json

import pytest

from conftest import SOURCE_DIR, run_chimera

TINY = SOURCE_DIR / "configs" / "tiny.yaml"

# Memory values per kind at the tiny sizes of configs/tiny.yaml.
TINY_VALUES = {
    "kinaema": 4 * 64,
    "gru": 64,
    "lru": 2 * 32,
    "xlstm": 2 * 32 * 32 + 2 * 32 + 2,
    "moog": 8 * 48,
    "ema": 4 * 96,
}


@pytest.mark.parametrize("kind", sorted(TINY_VALUES))
def test_info_reports_memory_values(kind):
    r = run_chimera("info", "--config", TINY, "--json", f"model.student.kind={kind}")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["memory_kind"] == kind
    assert info["memory_values"] == TINY_VALUES[kind]
    assert info["models"]["student"]["flops"]["memory_update"] > 0


def test_unknown_kind_is_a_config_error():
    r = run_chimera("config", "print", "--config", TINY, "model.student.kind=lstm")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "model.student.kind" in lines[0] and "kinaema|moog|lru|ema|xlstm|gru" in lines[0]


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    root = tmp_path_factory.mktemp("kinds")
    r = run_chimera("simulate", "--config", TINY, "data.split=train", cwd=root)
    assert r.returncode == 0, r.stderr
    return root


def test_non_distillable_kind_trains_rpe_only_and_evaluates(work):
    # distill.weight keeps tiny.yaml's 0.001 and the teacher checkpoint does not exist:
    # the gru memory has no slots, so the teacher is never opened.
    r = run_chimera("distill", "--config", TINY, "model.student.kind=gru", "train.steps=2",
                    "distill.teacher=live", "distill.teacher_checkpoint=does-not-exist",
                    "distill.out=runs/gru", cwd=work)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert "training with L_RPE only" in r.stderr
    assert r.stderr.count("training with L_RPE only") == 1

    # Resuming that run as another kind names both kinds.
    r = run_chimera("distill", "--config", TINY, "model.student.kind=lru", "train.steps=3", "distill.weight=0",
                    "distill.out=runs/gru", "checkpoint.resume=auto", cwd=work)
    assert r.returncode != 0
    assert "model.student.kind=gru" in r.stderr and "model.student.kind=lru" in r.stderr, r.stderr

    # eval takes a mix of kinds and reports each one's memory size.
    r = run_chimera("distill", "--config", TINY, "model.student.kind=ema", "train.steps=1", "distill.weight=0",
                    "distill.out=runs/ema", cwd=work)
    assert r.returncode == 0, r.stderr[-2000:]
    r = run_chimera("eval", "--config", TINY, "eval.split=train", "eval.seq_lens=[16]", "eval.episodes=2",
                    "eval.checkpoints=[runs/gru,runs/ema]", "eval.out=runs/eval", cwd=work)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    results = json.loads((work / "runs" / "eval" / "results.json").read_text())
    sizes = sorted(m["memory_values"] for m in results["models"])
    assert sizes == sorted([TINY_VALUES["gru"], TINY_VALUES["ema"]])
