"""The fuzzers of ``bench/`` on a small fixed budget, so every CI run mutates frames anew.

The long runs (100 000 inputs a target) are ``bench/fuzz_parsers.py`` and
``bench/fuzz_mavlink.py``; here each runs as a separate process, as a user would run it, and
must exit 0: no parser raised anything but ParseError, no stream decoder raised, whole and
chunked feeds agreed, and every good MAVLink frame after a bad input was decoded. The
fuzzers start from the committed seed corpus, ``tests/data/fuzz/`` (and valid frames of
``tests/drivers/frames.py``); each must have read its protocol's entries.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

# Only computes: runs in the parallel pass of make test (tests/conftest.py).
pytestmark = pytest.mark.cpu_bound

BENCH = Path(__file__).resolve().parents[2] / "bench"


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, timeout=300, check=False
    )


def test_every_parser_survives_a_fixed_fuzz_budget() -> None:
    r = _run(str(BENCH / "fuzz_parsers.py"), "--runs", "200", "--engine", "hypothesis")
    assert r.returncode == 0, r.stdout + r.stderr
    rows = [ln.split() for ln in r.stdout.splitlines() if ln.rstrip().endswith(" s")]
    assert len(rows) >= 9  # one row a protocol: a target that silently ran nothing fails
    assert all(row[1] == "ok" and row[2] == "200" for row in rows), r.stdout
    assert all(row[5] == "seeds" and int(row[4]) >= 3 for row in rows), r.stdout


def test_mavlink_decoder_resynchronizes_within_a_frame_under_fuzzing() -> None:
    r = _run(str(BENCH / "fuzz_mavlink.py"), "5000", "20261220")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "5000" in r.stdout
    assert "seed corpus: 5 entries" in r.stdout
