"""Shared fixtures for the Python tests: the chimera binary and the repo."""
import os
import subprocess
from pathlib import Path

import pytest

SOURCE_DIR = Path(os.environ.get("CHIMERA_SOURCE_DIR", Path(__file__).resolve().parents[2]))
CHIMERA_BIN = str(Path(os.environ.get("CHIMERA_BIN", SOURCE_DIR / "build" / "chimera")).resolve())


def run_chimera(*args, cwd=None, timeout=600, env=None):
    """Runs `chimera ARGS...`; returns the CompletedProcess (text mode)."""
    return subprocess.run([CHIMERA_BIN, *map(str, args)], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=env)


@pytest.fixture
def chimera():
    return run_chimera


@pytest.fixture
def configs():
    return SOURCE_DIR / "configs"
