"""External tools a test needs (prometheus, promtool, ...): without them the test skips and
says which are missing, unless CHIMERA_REQUIRE_TOOLS=1 (CI sets it), where it fails instead.
GPU nodes, for one, lack the Prometheus binaries.

    need_tools("promtool")   # at the top of a test or fixture (a module-scoped fixture skips
                             # every test that uses it)
"""
import os
import shutil

import pytest

REQUIRE_ENV = "CHIMERA_REQUIRE_TOOLS"


def required():
    return os.environ.get(REQUIRE_ENV) == "1"


def missing_reason(*tools):
    """'' when every tool is on PATH, else why the test cannot run."""
    missing = [t for t in tools if shutil.which(t) is None]
    if not missing:
        return ""
    return (f"needs {' '.join(missing)} on PATH (scripts/setup.sh installs them); "
            f"set {REQUIRE_ENV}=1 to make this a failure")


def need_tools(*tools):
    """Skips (or, with CHIMERA_REQUIRE_TOOLS=1, fails) the calling test when a tool is missing."""
    reason = missing_reason(*tools)
    if not reason:
        return
    if required():
        pytest.fail(f"{REQUIRE_ENV}=1 and {reason.split(';')[0]}", pytrace=False)
    pytest.skip(reason)

