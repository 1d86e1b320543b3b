"""Loader for the Victoria Park dataset (ACFR; Guivant & Nebot, IEEE T-RA 17(3), 2001), in
the form kept in ``shared/data/victoria_park`` (see its SOURCE.txt):

* ``aa3_dr.mat``: wheel-encoder speed [m/s], steering angle [rad] and time [ms], 40 Hz;
* ``aa3_gpsx.mat``: GPS fixes already in local metres (``Lo_m`` east-ish, ``La_m``
  north-ish) and their times [ms] on the same clock;
* ``gtsam_victoria_park.txt``: GTSAM's pre-processed graph: relative-pose odometry between
  consecutive poses and tree sightings ``(lx, ly)`` in the vehicle frame, with the tree id
  the original association gave it (an evaluation with unknown association must not use it).

The graph has no timestamps. ``pose_times_ns`` puts its poses on the ``.mat`` clock by
matching cumulative path length against dead reckoning of the ``.mat`` odometry (the two
agree to 0.01 % over the 4 km drive).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from cslam_hil.datasets.matfile import read_mat

__all__ = [
    "ENCODER_OFFSET_M",
    "WHEELBASE_M",
    "GpsTrack",
    "PoseGraph",
    "VictoriaParkDataset",
    "WheelOdometry",
    "load_gps",
    "load_gtsam_graph",
    "load_victoria_park",
    "load_wheel_odometry",
    "pose_times_ns",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

# Vehicle constants from the dataset's notes: axle distance, and the lateral offset of the
# encoder wheel (rear left) from the centre line.
WHEELBASE_M = 2.83
ENCODER_OFFSET_M = 0.76


@dataclass(frozen=True)
class WheelOdometry:
    """Encoder speed at the rear left wheel and front steering angle, by time."""

    t_ns: IntArray
    speed_mps: FloatArray
    steering_rad: FloatArray

    def centre_speed_mps(self) -> FloatArray:
        """Speed of the rear-axle centre: ``v_c = v_e / (1 - tan(alpha) H / L)`` (the
        encoder wheel is ``H`` to the left of the centre line, so it turns on a wider circle
        in a left turn)."""
        return np.asarray(
            self.speed_mps / (1.0 - np.tan(self.steering_rad) * ENCODER_OFFSET_M / WHEELBASE_M)
        )

    def yaw_rate_radps(self) -> FloatArray:
        """Bicycle model: ``psi' = v_c tan(alpha) / L``."""
        return np.asarray(self.centre_speed_mps() * np.tan(self.steering_rad) / WHEELBASE_M)


@dataclass(frozen=True)
class GpsTrack:
    """GPS fixes in local metres (east-ish, north-ish), by time."""

    t_ns: IntArray
    xy_m: FloatArray


@dataclass(frozen=True)
class PoseGraph:
    """GTSAM's graph: odometry ``(dx_m, dy_m, dpsi_rad)`` from pose ``k`` to ``k + 1`` in
    pose ``k``'s frame, with covariances (3x3); tree sightings from pose ``sighting_pose``
    at ``sighting_xy_m`` in that pose's frame, with covariances (2x2) and the file's tree
    ids. Poses are renumbered 0..N-1 along the odometry chain."""

    odometry: FloatArray
    odometry_covariance: FloatArray
    sighting_pose: IntArray
    sighting_xy_m: FloatArray
    sighting_covariance: FloatArray
    sighting_tree_id: IntArray

    @property
    def pose_count(self) -> int:
        return int(self.odometry.shape[0]) + 1


@dataclass(frozen=True)
class VictoriaParkDataset:
    path: Path
    wheel: WheelOdometry
    gps: GpsTrack
    graph: PoseGraph
    pose_t_ns: IntArray


def _ms_to_ns(t_ms: npt.NDArray[np.generic]) -> IntArray:
    return np.rint(np.asarray(t_ms, dtype=np.float64).ravel() * 1e3).astype(np.int64) * 1000


def load_wheel_odometry(path: str | Path) -> WheelOdometry:
    mat = read_mat(path)
    for name in ("time", "speed", "steering"):
        if name not in mat:
            raise ValueError(f"{path}: variable {name!r} missing (have {sorted(mat)})")
    return WheelOdometry(
        t_ns=_ms_to_ns(mat["time"]),
        speed_mps=mat["speed"].astype(np.float64).ravel(),
        steering_rad=mat["steering"].astype(np.float64).ravel(),
    )


def load_gps(path: str | Path) -> GpsTrack:
    mat = read_mat(path)
    for name in ("timeGps", "Lo_m", "La_m"):
        if name not in mat:
            raise ValueError(f"{path}: variable {name!r} missing (have {sorted(mat)})")
    xy = np.column_stack((mat["Lo_m"].ravel(), mat["La_m"].ravel())).astype(np.float64)
    return GpsTrack(t_ns=_ms_to_ns(mat["timeGps"]), xy_m=xy)


def load_gtsam_graph(path: str | Path) -> PoseGraph:
    """Parse ``ODOMETRY i j dx dy dtheta c11 c12 c13 c22 c23 c33`` and
    ``LANDMARK pose tree lx ly c11 c12 c22`` lines (upper triangles of covariances)."""
    edges: list[list[float]] = []
    sightings: list[list[float]] = []
    with Path(path).open() as f:
        for number, line in enumerate(f, start=1):
            fields = line.split()
            if not fields:
                continue
            if fields[0] == "ODOMETRY" and len(fields) == 12:
                edges.append([float(v) for v in fields[1:]])
            elif fields[0] == "LANDMARK" and len(fields) == 8:
                sightings.append([float(v) for v in fields[1:]])
            else:
                raise ValueError(f"{path}:{number}: unexpected line {line.strip()!r}")
    e = np.array(edges).reshape(-1, 11)
    ids_from = np.rint(e[:, 0]).astype(np.int64)
    ids_to = np.rint(e[:, 1]).astype(np.int64)
    # Pose ids skip the integers GTSAM gave to trees; the chain order is what counts.
    if np.any(ids_from[1:] != ids_to[:-1]) or np.any(ids_to <= ids_from):
        raise ValueError(f"{path}: odometry edges do not form one chain in file order")
    index_of = {int(k): i for i, k in enumerate(np.concatenate((ids_from[:1], ids_to)))}
    c = e[:, 5:11]
    odometry_covariance = np.stack(
        [
            np.column_stack((c[:, 0], c[:, 1], c[:, 2])),
            np.column_stack((c[:, 1], c[:, 3], c[:, 4])),
            np.column_stack((c[:, 2], c[:, 4], c[:, 5])),
        ],
        axis=1,
    )
    s = np.array(sightings).reshape(-1, 7)
    pose_ids = np.rint(s[:, 0]).astype(np.int64)
    unknown = [int(p) for p in pose_ids if int(p) not in index_of]
    if unknown:
        raise ValueError(f"{path}: sightings from poses not in the chain, e.g. {unknown[0]}")
    sighting_covariance = np.stack(
        [np.column_stack((s[:, 4], s[:, 5])), np.column_stack((s[:, 5], s[:, 6]))], axis=1
    )
    return PoseGraph(
        odometry=e[:, 2:5].copy(),
        odometry_covariance=odometry_covariance,
        sighting_pose=np.array([index_of[int(p)] for p in pose_ids], dtype=np.int64),
        sighting_xy_m=s[:, 2:4].copy(),
        sighting_covariance=sighting_covariance,
        sighting_tree_id=np.rint(s[:, 1]).astype(np.int64),
    )


def pose_times_ns(graph: PoseGraph, wheel: WheelOdometry) -> IntArray:
    """Time of each graph pose on the ``.mat`` clock, by path length.

    ``S(t)`` is the rear-axle-centre path length of the wheel odometry (zero-order hold,
    linear between samples) and ``s_k`` the graph's path length at pose ``k``, scaled by
    ``S_end / s_end`` (~1 + 1e-4) so the last pose lands at the end of the drive; pose ``k``
    gets the first time where ``S(t) = s_k``. The graph has poses every ~0.2 s while the
    truck moves and almost none while it stands, so a stop shows up as one long step and
    the few poses that crawl by millimetres get times a few ms apart; times never decrease.
    """
    t = wheel.t_ns
    speed = np.abs(wheel.centre_speed_mps())
    dt = np.diff(t).astype(np.float64) * 1e-9
    S = np.concatenate(([0.0], np.cumsum(speed[:-1] * dt)))
    s = np.concatenate(([0.0], np.cumsum(np.hypot(graph.odometry[:, 0], graph.odometry[:, 1]))))
    s = s * (S[-1] / s[-1])
    # First sample with S >= s_k; S[i-1] < s_k <= S[i], so the divisor is positive.
    i = np.clip(np.searchsorted(S, s, side="left"), 1, S.shape[0] - 1)
    tf = (t - t[0]).astype(np.float64)
    span = S[i] - S[i - 1]
    fraction = np.where(span > 0.0, (s - S[i - 1]) / np.where(span > 0.0, span, 1.0), 0.0)
    times = tf[i - 1] + np.clip(fraction, 0.0, 1.0) * (tf[i] - tf[i - 1])
    times[0] = 0.0
    return np.asarray(t[0] + np.rint(np.maximum.accumulate(times)).astype(np.int64))


def load_victoria_park(path: str | Path) -> VictoriaParkDataset:
    root = Path(path)
    if not root.is_dir():
        raise FileNotFoundError(f"Victoria Park directory not found: {root}")
    wheel = load_wheel_odometry(root / "aa3_dr.mat")
    graph = load_gtsam_graph(root / "gtsam_victoria_park.txt")
    return VictoriaParkDataset(
        path=root,
        wheel=wheel,
        gps=load_gps(root / "aa3_gpsx.mat"),
        graph=graph,
        pose_t_ns=pose_times_ns(graph, wheel),
    )
