"""Shared fixtures.

Tests that use the real recordings in ``../shared/data`` take the ``shared_data`` fixture.
When that folder is absent they skip with the reason, except under ``CI=true``, where a
missing data folder is a failure (CI always has it). The small captures committed in
``tests/data/<format>/`` (a good one and a corrupt one per decoder format, see their
SOURCE.md) come with the ``test_data`` fixture and are always there.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
TEST_DATA = REPO_ROOT / "tests" / "data"


def _shared_data_dir() -> Path:
    configured = os.environ.get("CSLAM_SHARED_DATA")
    if configured:
        return Path(configured)
    return REPO_ROOT.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    path = _shared_data_dir()
    if not path.is_dir():
        message = f"shared recordings not found at {path} (set CSLAM_SHARED_DATA)"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(message)
        pytest.skip(message)
    return path


@pytest.fixture(scope="session")
def test_data() -> Path:
    return TEST_DATA


# Tests in these folders run processes, ptys and sockets against the wall clock (rates,
# timeouts, "at most the last second lost"). `make test` runs them one at a time after the
# rest, which is CPU-bound and runs on every core (pytest-xdist). A test there that only
# computes (decodes files, fuzzes parsers, simulates) is marked cpu_bound and runs with the
# rest.
REALTIME_DIRS = ("cli", "config", "drivers", "faults", "link", "recording", "runtime")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    tests_dir = REPO_ROOT / "tests"
    for item in items:
        relative = item.path.relative_to(tests_dir)
        if relative.parts[0] in REALTIME_DIRS and item.get_closest_marker("cpu_bound") is None:
            item.add_marker(pytest.mark.realtime)
