"""The NIS judgement of the boat's estimate (runtime/consistency.py) and its way into the
health monitor: /health, the DEGRADED change the daemon sends as STATUSTEXT, and the
analysis report's summary of a recorded /health."""

from __future__ import annotations

import math

import numpy as np

from cslam_hil.analysis.report import _consistency
from cslam_hil.analysis.tracks import LogData
from cslam_hil.core import chi_square_quantile
from cslam_hil.runtime.consistency import NisMonitor
from cslam_hil.runtime.health import HealthMonitor

_S = 1_000_000_000


def _feed(
    m: NisMonitor | HealthMonitor, t0_s: float, seconds: float, nis: float, gated: bool = False
) -> None:
    """One 2-dof update a second with this NIS."""
    add = m.add if isinstance(m, NisMonitor) else m.on_nis
    for k in range(int(seconds)):
        add(round((t0_s + k) * _S), nis, 2, not gated)


def test_consistent_nis_never_marks_the_estimate() -> None:
    rng = np.random.default_rng(3)
    m = NisMonitor()
    for k in range(600):  # ten minutes of chi-square(2) NIS at 1 Hz
        m.add(k * _S, float(rng.chisquare(2)), 2, True)
    assert m.windows == 19
    assert not m.inconsistent
    # One window in 40 above the 97.5 % bound by chance; never two in a row here.
    assert m.windows_above <= 2


def test_persistent_large_nis_marks_then_clears() -> None:
    m = NisMonitor()
    _feed(m, 0, 30, 2.0)
    _feed(m, 30, 30, 6.0)  # one window above: not yet
    _feed(m, 60, 1, 6.0)  # closes it
    assert m.windows_above == 1
    assert not m.inconsistent
    _feed(m, 61, 30, 6.0)
    assert m.inconsistent
    # The bound is the 97.5 % quantile of the mean of 30 chi-square(2) draws.
    assert m.last_bound == chi_square_quantile(0.975, 60) / 30
    assert m.last_mean_nis == 6.0
    assert "estimate inconsistent" in m.reason
    _feed(m, 91, 31, 1.5)  # a window within bounds clears it
    assert not m.inconsistent


def test_mostly_gated_windows_count_as_above() -> None:
    # A diverged filter gates its GPS: the NIS it accepts says nothing, the gating does.
    m = NisMonitor()
    _feed(m, 0, 61, 40.0, gated=True)
    assert m.inconsistent
    assert m.last_gated_share == 1.0
    assert math.isnan(m.last_mean_nis)
    assert m.as_dict()["last_mean_nis"] is None


def test_health_monitor_says_degraded_and_why() -> None:
    h = HealthMonitor({"gps0": ("gps", 5 * _S)})
    h.on_connect("gps0", 0)
    for k in range(100):
        h.on_message("gps0", k * _S)
        h.on_nis(k * _S, 1.0 if k < 30 else 9.0, 2, True)
    changes = h.evaluate(99 * _S)
    estimate = [c for c in changes if c.subject == "estimate"]
    assert len(estimate) == 1
    assert estimate[0].new == "degraded"
    assert estimate[0].text.startswith("DEGRADED: NIS above its bound")
    assert estimate[0].severity == 4  # STATUSTEXT warning
    snap = h.snapshot(99 * _S)
    assert snap["degraded"] is True
    assert snap["consistency"]["inconsistent"] is True  # type: ignore[index]


def test_report_summarizes_recorded_health() -> None:
    log = LogData()
    log.consistency = [
        (10 * _S, "boat1", False, "ok"),
        (11 * _S, "boat1", True, "NIS above its bound ..."),
        (12 * _S, "boat1", True, "NIS above its bound ..."),
        (11 * _S, "boat2", False, "ok"),
    ]
    out = _consistency(log, 10 * _S)
    assert out["boat1"]["health_samples"] == 3
    assert out["boat1"]["inconsistent_samples"] == 2
    assert out["boat1"]["first_inconsistent_s"] == 1.0
    assert out["boat2"]["inconsistent_samples"] == 0
