"""Exact golden files: the demo's metrics and the replay of its logs, bit for bit.

``test_demo_e2e.py`` compares a 60 s demo with tolerances (they absorb compiler and BLAS
differences). This test is for refactoring on one machine: a short, seeded run of the same
code path (``run_demo``: simulator -> encoders -> emulators -> boat daemons -> fusion node
-> single-boat replays -> analysis) must reproduce ``tests/golden/demo_metrics.json``
exactly (every float), and replaying each boat's log (``cslam-hil replay``'s code, with
the link's events and without) must reproduce ``tests/golden/demo_replay.json``: the count
and SHA-256 of every record of every topic the replay writes (estimates, poses, decoded
sensor batches, health, ticks, link events, maps).

What is not part of a run's result is left out: paths (temporary directories), wall-clock
durations (``elapsed_s``), figure files. After a deliberate change of behaviour,
regenerate with ``CSLAM_UPDATE_GOLDEN=1 pytest tests/sim/test_golden_exact.py`` and say
in the commit why the numbers moved. A different compiler or BLAS may change the last bits:
then the tolerance test is the one that counts.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import pytest

from cslam_hil.recording import read_messages
from cslam_hil.runtime.replay import replay
from cslam_hil.sim.demo import DemoOptions, DemoResult, run_demo

GOLDEN = Path(__file__).resolve().parents[1] / "golden"
METRICS = GOLDEN / "demo_metrics.json"
REPLAY = GOLDEN / "demo_replay.json"
# The smallest run that still fuses and withholds GNSS: 2 boats, 24 s, GNSS for 12 s,
# CLSF every 4 s (three fusions), the laser on.
OPTIONS = DemoOptions(
    vehicles=2, duration_s=24.0, seed=5, gps_withheld_after_s=12.0, fusion_period_s=4.0
)
UPDATE = os.environ.get("CSLAM_UPDATE_GOLDEN") == "1"


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> DemoResult:
    return run_demo(tmp_path_factory.mktemp("golden"), OPTIONS)


def _scrub(value: Any, out: Path) -> Any:
    """The metrics without what differs between identical runs (paths, wall time)."""
    if isinstance(value, dict):
        return {
            k: _scrub(v, out)
            for k, v in value.items()
            if k not in ("elapsed_s", "figures", "configs", "report")
        }
    if isinstance(value, list):
        return [_scrub(v, out) for v in value]
    if isinstance(value, str) and str(out) in value:
        return value.replace(str(out), "<out>")
    return value


def _digest(path: Path) -> dict[str, dict[str, Any]]:
    """Per topic: the number of records and the SHA-256 of their data in log order."""
    messages, report = read_messages(path)
    assert report.complete, report.error
    out: dict[str, dict[str, Any]] = {}
    hashes: dict[str, Any] = {}
    for m in messages:
        h = hashes.get(m.topic)
        if h is None:
            h = hashes[m.topic] = hashlib.sha256()
            out[m.topic] = {"records": 0}
        h.update(len(m.data).to_bytes(8, "little"))
        h.update(m.data)
        out[m.topic]["records"] += 1
    for topic, h in hashes.items():
        out[topic]["sha256"] = h.hexdigest()
    return dict(sorted(out.items()))


def _compare(path: Path, got: Any) -> None:
    text = json.dumps(got, indent=1, sort_keys=True) + "\n"
    if UPDATE:
        path.write_text(text)
    want = json.loads(path.read_text())
    assert got == want, f"{path.name} differs; see the module docstring"


def test_demo_metrics_are_bit_identical(demo: DemoResult) -> None:
    out = demo.metrics_path.parent.parent
    # Through JSON as the demo writes metrics.json: floats by repr, so equal text is equal bits.
    metrics = json.loads(json.dumps(demo.metrics, sort_keys=True))
    got = {"fusions": demo.fusions, "counts": demo.counts, "metrics": _scrub(metrics, out)}
    assert demo.fusions >= 2
    _compare(METRICS, json.loads(json.dumps(got, sort_keys=True)))


def test_replays_of_the_demo_logs_are_bit_identical(demo: DemoResult, tmp_path: Path) -> None:
    got: dict[str, Any] = {}
    for live, single in zip(demo.mcaps, demo.single_mcaps, strict=True):
        again = tmp_path / f"{live.stem}_replay.mcap"
        replay(live, again)
        got[live.stem] = _digest(again)
        got[single.stem] = _digest(single)  # the demo's own replay without the link
        # The replay with the link reproduces the live estimates.
        live_est = _digest(live)["/estimate"]
        assert got[live.stem]["/estimate"] == live_est
    _compare(REPLAY, got)
