"""Boat trajectories: a surface craft steering along a path, pushed by a current.

A path is a polyline of waypoints (closed for loops). The boat keeps a constant speed
through the water and steers by line-of-sight guidance toward a point a look-ahead distance
further along the path, with a first-order, rate-limited yaw response (a boat cannot turn
on the spot). A uniform water current is added to its velocity over ground, so its heading
and course differ and the DVL (bottom track, over ground) sees a sway velocity.

The result is ground truth sampled on a fixed clock: pose, body-frame velocity over ground
and yaw rate, which the sensor models turn into measurements.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from cslam_hil.sim.world import HarbourWorld

__all__ = [
    "GuidanceOptions",
    "Path",
    "Truth",
    "around_barge",
    "follow_path",
    "lawnmower",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class Path:
    """Waypoints in ENU metres, shape (K, 2); ``closed`` paths loop back to the first."""

    waypoints_enu_m: FloatArray
    closed: bool
    _seg: FloatArray = field(init=False, repr=False)
    _len: FloatArray = field(init=False, repr=False)
    _cum: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        w = np.asarray(self.waypoints_enu_m, dtype=float)
        if w.ndim != 2 or w.shape[1] != 2 or w.shape[0] < 2:
            raise ValueError(f"waypoints must have shape (K>=2, 2), got {w.shape}")
        b = np.roll(w, -1, axis=0) if self.closed else w[1:]
        a = w if self.closed else w[:-1]
        seg = np.concatenate([a, b], axis=1)
        ln = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
        object.__setattr__(self, "_seg", seg)
        object.__setattr__(self, "_len", ln)
        object.__setattr__(self, "_cum", np.concatenate([[0.0], np.cumsum(ln)]))

    def length_m(self) -> float:
        return float(self._cum[-1])

    def point_at(self, arc_m: float) -> FloatArray:
        """Point at arc length ``arc_m`` along the path (wrapped for closed paths)."""
        total = float(self._cum[-1])
        arc = arc_m % total if self.closed else min(max(arc_m, 0.0), total)
        k = min(int(np.searchsorted(self._cum, arc, side="right")) - 1, len(self._len) - 1)
        ln = float(self._len[k])
        f = 0.0 if ln == 0.0 else (arc - float(self._cum[k])) / ln
        seg = self._seg[k]
        out: FloatArray = seg[:2] + f * (seg[2:] - seg[:2])
        return out

    def project(
        self, xy: FloatArray, near_arc_m: float | None = None, window_m: float = 30.0
    ) -> float:
        """Arc length of the point of the path nearest to ``xy``; with ``near_arc_m``, only
        segments within ``window_m`` of that arc count (a path that passes the same place
        twice, a repeated lap, must not jump to the later pass)."""
        a, b = self._seg[:, :2], self._seg[:, 2:]
        ab = b - a
        ln2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
        f = np.clip(np.einsum("ij,ij->i", xy - a, ab) / ln2, 0.0, 1.0)
        proj = a + f[:, None] * ab
        d = np.hypot(proj[:, 0] - xy[0], proj[:, 1] - xy[1])
        if near_arc_m is not None and not self.closed:
            seg_start, seg_end = self._cum[:-1], self._cum[1:]
            outside = (seg_end < near_arc_m - window_m) | (seg_start > near_arc_m + window_m)
            d = np.where(outside, np.inf, d)
        k = int(np.argmin(d))
        return float(self._cum[k] + f[k] * self._len[k])


@dataclass(frozen=True, slots=True)
class Truth:
    """Ground truth of one boat on a fixed clock.

    ``u_mps``/``v_mps`` are the body-frame velocity over ground (x forward, y left),
    ``r_radps`` the yaw rate; yaw is counter-clockwise from east.
    """

    t_ns: IntArray
    x_m: FloatArray
    y_m: FloatArray
    yaw_rad: FloatArray
    u_mps: FloatArray
    v_mps: FloatArray
    r_radps: FloatArray

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    def index_at(self, t_ns: int) -> int:
        """Index of the last truth sample at or before ``t_ns``."""
        return max(0, int(np.searchsorted(self.t_ns, t_ns, side="right")) - 1)

    def pose_at(self, t_ns: int) -> tuple[float, float, float]:
        """Pose linearly interpolated at ``t_ns`` (yaw interpolated on the circle)."""
        i = self.index_at(t_ns)
        if i >= len(self) - 1:
            return float(self.x_m[-1]), float(self.y_m[-1]), float(self.yaw_rad[-1])
        f = (t_ns - int(self.t_ns[i])) / float(self.t_ns[i + 1] - self.t_ns[i])
        dyaw = math.remainder(float(self.yaw_rad[i + 1] - self.yaw_rad[i]), math.tau)
        return (
            float(self.x_m[i] + f * (self.x_m[i + 1] - self.x_m[i])),
            float(self.y_m[i] + f * (self.y_m[i + 1] - self.y_m[i])),
            math.remainder(float(self.yaw_rad[i]) + f * dyaw, math.tau),
        )


@dataclass(frozen=True, slots=True)
class GuidanceOptions:
    """How the boat steers and moves."""

    speed_mps: float = 1.5  # speed through the water
    lookahead_m: float = 6.0  # line-of-sight guidance look-ahead along the path
    yaw_gain_per_s: float = 0.8  # commanded yaw rate per radian of heading error
    max_yaw_rate_radps: float = math.radians(12.0)  # turn-rate limit of the hull
    yaw_time_constant_s: float = 1.5  # first-order lag of the yaw rate response
    speed_wobble_mps: float = 0.05  # slow random variation of speed (throttle, waves)

    def validate(self) -> None:
        if self.speed_mps <= 0 or self.lookahead_m <= 0 or self.max_yaw_rate_radps <= 0:
            raise ValueError("speed_mps, lookahead_m and max_yaw_rate_radps must be positive")
        if self.yaw_time_constant_s <= 0 or self.yaw_gain_per_s <= 0:
            raise ValueError("yaw_time_constant_s and yaw_gain_per_s must be positive")


def follow_path(
    path: Path,
    *,
    duration_s: float,
    rng: np.random.Generator,
    start_arc_m: float = 0.0,
    current_enu_mps: tuple[float, float] = (0.0, 0.0),
    options: GuidanceOptions | None = None,
    dt_s: float = 0.01,
) -> Truth:
    """Simulate the boat along ``path`` for ``duration_s`` on a ``dt_s`` clock."""
    opts = options or GuidanceOptions()
    opts.validate()
    n = round(duration_s / dt_s) + 1
    t_ns = np.arange(n, dtype=np.int64) * round(dt_s * 1e9)
    x = np.empty(n)
    y = np.empty(n)
    yaw = np.empty(n)
    u = np.empty(n)
    v = np.empty(n)
    r = np.empty(n)
    p = path.point_at(start_arc_m)
    ahead = path.point_at(start_arc_m + opts.lookahead_m)
    px, py = float(p[0]), float(p[1])
    psi = math.atan2(float(ahead[1] - p[1]), float(ahead[0] - p[0]))
    rate = 0.0
    wobble = 0.0
    arc = start_arc_m
    total = path.length_m()
    cx, cy = current_enu_mps
    alpha = math.exp(-dt_s / 20.0)  # speed wobble correlation time 20 s
    guidance_every = max(1, round(0.1 / dt_s))  # the autopilot steers at 10 Hz
    cmd = 0.0
    for k in range(n):
        if k % guidance_every == 0:
            # LOS guidance toward a point ahead of the nearest path point.
            arc_here = path.project(np.array([px, py]), near_arc_m=arc)
            if path.closed:
                # Take the projection on the lap nearest the previous arc (no lap jumps).
                arc_here += round((arc - arc_here) / total) * total
            arc = max(arc, arc_here)
            target = path.point_at(arc + opts.lookahead_m)
            desired = math.atan2(float(target[1]) - py, float(target[0]) - px)
            err = math.remainder(desired - psi, math.tau)
            cmd = max(
                -opts.max_yaw_rate_radps, min(opts.max_yaw_rate_radps, opts.yaw_gain_per_s * err)
            )
        rate += (cmd - rate) * (dt_s / opts.yaw_time_constant_s)
        wobble = alpha * wobble + math.sqrt(1 - alpha * alpha) * opts.speed_wobble_mps * float(
            rng.standard_normal()
        )
        speed = opts.speed_mps + wobble
        c, s = math.cos(psi), math.sin(psi)
        vx = speed * c + cx  # velocity over ground, ENU
        vy = speed * s + cy
        x[k], y[k], yaw[k], r[k] = px, py, psi, rate
        u[k] = c * vx + s * vy
        v[k] = -s * vx + c * vy
        px += vx * dt_s
        py += vy * dt_s
        psi = math.remainder(psi + rate * dt_s, math.tau)
    return Truth(t_ns=t_ns, x_m=x, y_m=y, yaw_rad=yaw, u_mps=u, v_mps=v, r_radps=r)


def around_barge(
    world: HarbourWorld, standoff_m: float, *, clockwise: bool = False, corner_cut_m: float = 4.0
) -> Path:
    """A loop around the barge at ``standoff_m`` from its sides, with chamfered corners."""
    b = world.barge
    hl, hw = b.length_m / 2 + standoff_m, b.width_m / 2 + standoff_m
    k = min(corner_cut_m, hw * 0.9, hl * 0.9)
    local = np.array(
        [
            [hl, -hw + k],
            [hl, hw - k],
            [hl - k, hw],
            [-hl + k, hw],
            [-hl, hw - k],
            [-hl, -hw + k],
            [-hl + k, -hw],
            [hl - k, -hw],
        ]
    )
    if clockwise:
        local = local[::-1].copy()
    c, s = math.cos(b.yaw_rad), math.sin(b.yaw_rad)
    rot = np.array([[c, -s], [s, c]])
    return Path(local @ rot.T + np.asarray(b.center_enu_m), closed=True)


def lawnmower(
    origin_enu_m: tuple[float, float],
    heading_rad: float,
    leg_length_m: float,
    spacing_m: float,
    n_legs: int,
    *,
    closed: bool = True,
) -> Path:
    """A survey pattern of ``n_legs`` parallel legs; closed patterns return to the start."""
    if n_legs < 1 or leg_length_m <= 0 or spacing_m <= 0:
        raise ValueError("n_legs >= 1 and positive leg_length_m, spacing_m are required")
    pts = []
    for i in range(n_legs):
        a, b = (0.0, leg_length_m) if i % 2 == 0 else (leg_length_m, 0.0)
        pts.append((a, i * spacing_m))
        pts.append((b, i * spacing_m))
    local = np.array(pts)
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    rot = np.array([[c, -s], [s, c]])
    return Path(local @ rot.T + np.asarray(origin_enu_m), closed=closed)
