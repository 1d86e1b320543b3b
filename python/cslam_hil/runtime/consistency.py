"""Is the estimate consistent with its absolute measurements? NIS over time windows.

A filter that diverges at sea still reports a small covariance: what gives it away is the
normalized innovation squared (NIS) of its absolute updates (GPS, heading). Over a window
of measurement time the sum of the accepted updates' NIS is chi-square with the sum of their
degrees of freedom when the filter is consistent; a window whose sum lies above that
distribution's 97.5 % quantile, or in which most updates were gated (the gate truncates
the NIS of a diverged filter, so gating is the other face of a large NIS), is *above its
bound*. ``persist_windows`` such windows in a row mark the estimate inconsistent; one window
within bounds clears it. Windows run on measurement time, so a replay judges the same.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cslam_hil.core.ekf import chi_square_quantile

__all__ = ["NisMonitor"]

# The window of the evaluation diagnostics (eval/diagnostics.py), for a like judgement.
WINDOW_S = 30.0
UPPER_PROBABILITY = 0.975
PERSIST_WINDOWS = 2
# A window is judged only with this many formed innovations; fewer say nothing.
MIN_UPDATES = 5
GATED_SHARE_LIMIT = 0.5


@dataclass(slots=True)
class NisMonitor:
    """See the module docstring."""

    window_s: float = WINDOW_S
    persist_windows: int = PERSIST_WINDOWS
    inconsistent: bool = False
    windows: int = 0  # judged windows
    windows_above: int = 0
    last_mean_nis: float = math.nan
    last_bound: float = math.nan
    last_gated_share: float = math.nan
    _start_ns: int | None = None
    _sum: float = 0.0
    _dof: int = 0
    _accepted: int = 0
    _formed: int = 0
    _streak: int = 0

    def add(self, t_ns: int, nis: float, dof: int, accepted: bool) -> None:
        """One absolute update at measurement time ``t_ns`` (NaN NIS: none formed)."""
        if self._start_ns is None:
            self._start_ns = t_ns
        width = round(self.window_s * 1e9)
        while t_ns >= self._start_ns + width:
            self._close()
            self._start_ns += width
        if not math.isfinite(nis):
            return
        self._formed += 1
        if accepted:
            self._accepted += 1
            self._sum += nis
            self._dof += dof

    def _close(self) -> None:
        formed, accepted = self._formed, self._accepted
        total, dof = self._sum, self._dof
        self._sum, self._dof, self._accepted, self._formed = 0.0, 0, 0, 0
        if formed < MIN_UPDATES:
            return
        self.windows += 1
        gated_share = 1.0 - accepted / formed
        bound = chi_square_quantile(UPPER_PROBABILITY, dof) / accepted if accepted else math.nan
        mean = total / accepted if accepted else math.nan
        above = gated_share > GATED_SHARE_LIMIT or (accepted > 0 and mean > bound)
        self.last_mean_nis, self.last_bound, self.last_gated_share = mean, bound, gated_share
        if above:
            self.windows_above += 1
            self._streak += 1
        else:
            self._streak = 0
        self.inconsistent = self._streak >= self.persist_windows

    @property
    def reason(self) -> str:
        """What the operator reads when the estimate is inconsistent."""
        return (
            f"NIS above its bound for {self._streak} windows of {self.window_s:.0f} s (mean "
            f"{self.last_mean_nis:.1f} > {self.last_bound:.1f}, "
            f"{100 * self.last_gated_share:.0f} % gated): estimate inconsistent"
        )

    def as_dict(self) -> dict[str, object]:
        def finite(x: float) -> float | None:
            return x if math.isfinite(x) else None

        return {
            "inconsistent": self.inconsistent,
            "window_s": self.window_s,
            "windows": self.windows,
            "windows_above_bound": self.windows_above,
            "last_mean_nis": finite(self.last_mean_nis),
            "last_bound": finite(self.last_bound),
            "last_gated_share": finite(self.last_gated_share),
        }
