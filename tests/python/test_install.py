"""`cmake --install` gives a chimera that works from any folder: the binary in PREFIX/bin, the files
it reads (configs, the plot script, the bench references) in PREFIX/share/chimera, found there by
common/resource_path.h rather than in the source tree it was built from."""
import subprocess
from pathlib import Path

import h5py
import pytest

from conftest import CHIMERA_BIN


@pytest.fixture(scope="module")
def prefix(tmp_path_factory):
    prefix = tmp_path_factory.mktemp("install") / "prefix"
    result = subprocess.run(["cmake", "--install", str(Path(CHIMERA_BIN).parent), "--prefix", str(prefix)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    return prefix


def run(prefix, *args, cwd):
    return subprocess.run([str(prefix / "bin" / "chimera"), *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=300)


def test_the_install_holds_the_binary_and_its_files(prefix):
    share = prefix / "share" / "chimera"
    for relative in ["configs/quickstart.yaml", "configs/repro-h100.yaml", "trainer/eval/plot_report.py",
                     "bench/reference/bench_reference.py"]:
        assert (share / relative).is_file(), relative
    assert (prefix / "bin" / "chimera").is_file()


def test_installed_chimera_prints_help_and_config_and_simulates_from_another_folder(prefix, tmp_path):
    config = prefix / "share" / "chimera" / "configs" / "quickstart.yaml"
    result = run(prefix, "quickstart", "--help", cwd=tmp_path)
    assert result.returncode == 0 and "--out" in result.stdout, result.stderr
    result = run(prefix, "config", "print", "--config", config, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "episode_length: 64" in result.stdout
    # The quickstart's first stage, from the installed config, in this folder.
    result = run(prefix, "simulate", "--config", config, "data.episodes=2", "data.episode_length=8",
                 "data.alt_per_episode=2", "data.split=train", "data.out=data/train.h5", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    with h5py.File(tmp_path / "data" / "train.h5", "r") as f:
        assert len(f.keys()) > 0


def test_installed_quickstart_reads_the_installed_default_config(prefix, tmp_path):
    # A broken installed quickstart.yaml is what quickstart reports: it read that file, not the
    # source tree's.
    config = prefix / "share" / "chimera" / "configs" / "quickstart.yaml"
    original = config.read_text()
    try:
        config.write_text("data: [unclosed\n")
        result = run(prefix, "quickstart", "--out", "q", cwd=tmp_path)
        assert result.returncode != 0
        assert str(config) in result.stderr, result.stderr
    finally:
        config.write_text(original)
