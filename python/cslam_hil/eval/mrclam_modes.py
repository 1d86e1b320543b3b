"""The MRCLAM evaluation modes, apart from :mod:`cslam_hil.eval.mrclam` so that the CLI can
list them without importing the evaluation (numpy, the analysis package, matplotlib)."""

from __future__ import annotations

__all__ = ["MODES"]

# Mode name -> implementing module (imported lazily so a mode needing the C++ filter does
# not break dead reckoning when the core is missing).
MODES: dict[str, str] = {
    "deadreckoning": "cslam_hil.eval.mrclam.deadreckoning",
    "ekf": "cslam_hil.eval.mrclam.ekf",
    "clsf": "cslam_hil.eval.mrclam.clsf",
    "centralized": "cslam_hil.eval.mrclam.centralized",
    "smoother": "cslam_hil.eval.mrclam.smoother",
}
