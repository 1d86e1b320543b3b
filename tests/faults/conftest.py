"""The fault-injection suite: every test here carries the ``faults`` marker, as do the fault
tests that live beside the code they guard (hostile lines, link replay and flood, task
supervision), so ``pytest -m faults`` runs all of it. Everything is bounded in time and
stays on 127.0.0.1 (ptys, loopback sockets, a tmpfs in a private mount namespace).

Random choices (kill instants, garbage) come from ``fault_rng``, seeded by
``CSLAM_FAULT_SEED`` (default: a fixed seed), and the seed is printed: a failure is
reproduced with ``CSLAM_FAULT_SEED=<seed> pytest tests/faults/...``.
"""

from __future__ import annotations

import os
import random
import sys
from pathlib import Path

import pytest

DEFAULT_SEED = 20261220
# The helpers of the daemon tests (boat_config, run_on_emulators), the driver tests (frames:
# frame cutting, the fuzzed protocols) and the link tests (node_toml) are shared, not copied.
for _helpers in ("runtime", "drivers", "link"):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / _helpers))


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    here = Path(__file__).parent
    for item in items:
        if here in Path(str(item.path)).parents:
            item.add_marker(pytest.mark.faults)


@pytest.fixture
def fault_seed(request: pytest.FixtureRequest) -> int:
    seed = int(os.environ.get("CSLAM_FAULT_SEED", DEFAULT_SEED))
    print(f"\n{request.node.name}: CSLAM_FAULT_SEED={seed}")
    return seed


@pytest.fixture
def fault_rng(fault_seed: int) -> random.Random:
    return random.Random(fault_seed)
