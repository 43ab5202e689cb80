"""Shared fixtures: the FMUs are built once per test session, from this checkout."""
from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# Import the whole library before any FMU is loaded, so that this process uses the
# checkout's modules (the FMUs bundle their own copy under a private name anyway).
import controller  # noqa: E402,F401


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    from controller.fmi.build import build_all
    out = tmp_path_factory.mktemp("fmus")
    build_all(out)
    return out


@pytest.fixture(scope="session")
def plant_fmu(fmu_dir) -> Path:
    return fmu_dir / "NpsAuvPlant.fmu"


@pytest.fixture(scope="session")
def controller_fmu(fmu_dir) -> Path:
    path = fmu_dir / "PtnsmcController.fmu"
    if not path.exists():
        pytest.skip("controller FMU source not present")
    return path


# pythonfmu's native library tears the embedded interpreter state down from a C++ static
# destructor at process exit; in a process that imported numpy this can abort *after* the
# tests have finished (pythonfmu issue 228, DESIGN §11.8: "corrupted double-linked list",
# exit status 134). The test results are final by then, so the session ends with their exit
# status without running the native teardown.
def pytest_sessionfinish(session, exitstatus):
    session.config._ptnsmc_exitstatus = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    status = getattr(config, "_ptnsmc_exitstatus", None)
    if status is not None:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
