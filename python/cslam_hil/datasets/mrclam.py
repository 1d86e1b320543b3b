"""Loader for the UTIAS Multi-Robot Cooperative Localization and Mapping dataset (MRCLAM;
Leung, Halpern, Barfoot, Liu, IJRR 30(8), 2011).

Two directory layouts are read (see ``shared/data/mrclam/SOURCE.txt``):

* ``raw``: the files as UTIAS distributes them, 4 ``#`` header lines, times in UNIX epoch
  seconds with millisecond resolution;
* ``resampled``: the UTIAS resampling step's output (every stream on a 0.02 s grid, time
  re-based to 0 at the common start, no header lines).

The layout is detected from the files. Every time becomes integer nanoseconds
(``*_t_ns``) on the dataset's own clock: epoch for raw, seconds since the start for
resampled; both are rounded to the microsecond, well below the files' resolution.

The measurement files carry a *barcode* in their second column; it is mapped through
``Barcodes.dat`` to a subject: 1-5 are the robots (inter-robot sightings, kept apart in
``RobotLog.robot_sightings`` for the multi-vehicle filter), 6-20 the landmarks. Barcodes that
match no subject (e.g. 43 in Dataset 6 Robot 1) are dropped and counted.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import numpy.typing as npt

__all__ = [
    "EVENT_LANDMARK",
    "EVENT_ODOMETRY",
    "EVENT_ROBOT_SIGHTING",
    "ROBOT_SUBJECTS",
    "Events",
    "MrclamDataset",
    "RangeBearing",
    "RobotLog",
    "detect_layout",
    "load_mrclam",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
Layout = Literal["raw", "resampled"]

ROBOT_SUBJECTS = (1, 2, 3, 4, 5)
EVENT_ODOMETRY = 0
EVENT_LANDMARK = 1
EVENT_ROBOT_SIGHTING = 2

# Dataset 1's ground truth has the labels of landmarks 11 and 17 swapped relative to
# Barcodes.dat (SOURCE.txt: scoring without the swap gives ~2.2 m landmark RMSE for every
# method); the swap is applied to the scoring positions only.
_KNOWN_LABEL_SWAPS: dict[int, tuple[int, int]] = {1: (11, 17)}


@dataclass(frozen=True)
class RangeBearing:
    """Range-bearing sightings of subjects, in time order (ties keep file order).

    ``bearing_rad`` is in the robot body frame, counter-clockwise positive.
    """

    t_ns: IntArray
    subject: IntArray
    range_m: FloatArray
    bearing_rad: FloatArray

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])


@dataclass(frozen=True)
class Events:
    """One robot's inputs merged in time order: ``kind[i]`` (``EVENT_*``) says which stream
    ``index[i]`` points into. At equal times odometry comes first, then landmarks, then
    robot sightings, each in file order."""

    t_ns: IntArray
    kind: IntArray
    index: IntArray

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])


@dataclass(frozen=True)
class RobotLog:
    """Everything recorded by one robot.

    Odometry is the *commanded* forward speed and turn rate (not measured), held until the
    next sample. ``groundtruth_pose`` rows are Vicon ``(x_m, y_m, psi_rad)`` in the arena
    frame.
    """

    robot: int
    odometry_t_ns: IntArray
    odometry_v_mps: FloatArray
    odometry_omega_radps: FloatArray
    landmarks: RangeBearing
    robot_sightings: RangeBearing
    groundtruth_t_ns: IntArray
    groundtruth_pose: FloatArray
    dropped_unknown_barcodes: int

    def events(self) -> Events:
        """The odometry samples, landmark sightings and robot sightings merged in time order."""
        streams = (
            (EVENT_ODOMETRY, self.odometry_t_ns),
            (EVENT_LANDMARK, self.landmarks.t_ns),
            (EVENT_ROBOT_SIGHTING, self.robot_sightings.t_ns),
        )
        t = np.concatenate([times for _, times in streams])
        kind = np.concatenate([np.full(times.shape, k, dtype=np.int64) for k, times in streams])
        index = np.concatenate([np.arange(times.shape[0], dtype=np.int64) for _, times in streams])
        order = np.lexsort((index, kind, t))
        return Events(t_ns=t[order], kind=kind[order], index=index[order])


@dataclass(frozen=True)
class MrclamDataset:
    """A dataset directory: landmark ground truth, barcode map and the robots' logs."""

    path: Path
    layout: Layout
    dataset_number: int | None
    barcode_to_subject: dict[int, int]
    landmark_subject: IntArray
    landmark_position_m: FloatArray
    landmark_sd_m: FloatArray
    robots: dict[int, RobotLog] = field(default_factory=dict)
    landmark_label_swap: tuple[int, int] | None = None

    def landmark_scoring_positions(self) -> dict[int, FloatArray]:
        """Ground-truth landmark positions by subject, with the dataset's known label swap
        (``landmark_label_swap``) applied: the positions to score a map against."""
        positions = {
            int(s): self.landmark_position_m[i].copy() for i, s in enumerate(self.landmark_subject)
        }
        if self.landmark_label_swap is not None:
            a, b = self.landmark_label_swap
            positions[a], positions[b] = positions[b], positions[a]
        return positions


def _read_table(path: Path, columns: int) -> FloatArray:
    if not path.is_file():
        raise FileNotFoundError(f"MRCLAM file missing: {path}")
    table = np.loadtxt(path, comments="#", dtype=np.float64, ndmin=2)
    if table.size == 0:
        return np.zeros((0, columns))
    if table.shape[1] != columns:
        raise ValueError(f"{path}: expected {columns} columns, found {table.shape[1]}")
    return table


def _seconds_to_ns(t_s: FloatArray) -> IntArray:
    # Raw epoch seconds (~1.2e9) are exact to ~2e-7 s in float64, so microsecond rounding
    # recovers the files' millisecond stamps exactly.
    return np.rint(t_s * 1e6).astype(np.int64) * 1000


def detect_layout(path: str | Path) -> Layout:
    """``raw`` when the odometry file has header comments and epoch times, else ``resampled``."""
    odometry = Path(path) / "Robot1_Odometry.dat"
    with odometry.open() as f:
        first = f.readline()
    if first.startswith("#"):
        return "raw"
    t0 = float(first.split()[0])
    return "raw" if t0 > 1e8 else "resampled"


def _dataset_number(path: Path) -> int | None:
    match = re.search(r"Dataset(\d+)", path.resolve().name)
    return int(match.group(1)) if match else None


def _sightings(table: FloatArray, barcode_to_subject: dict[int, int]) -> tuple[FloatArray, int]:
    """Map column 2 from barcodes to subjects; rows with unknown barcodes are dropped."""
    barcodes = np.rint(table[:, 1]).astype(np.int64)
    subjects = np.array([barcode_to_subject.get(int(b), -1) for b in barcodes], dtype=np.int64)
    keep = subjects >= 0
    mapped = table[keep].copy()
    mapped[:, 1] = subjects[keep]
    return mapped, int((~keep).sum())


def _range_bearing(rows: FloatArray) -> RangeBearing:
    order = np.argsort(rows[:, 0], kind="stable")
    rows = rows[order]
    return RangeBearing(
        t_ns=_seconds_to_ns(rows[:, 0]),
        subject=np.rint(rows[:, 1]).astype(np.int64),
        range_m=rows[:, 2].copy(),
        bearing_rad=rows[:, 3].copy(),
    )


def load_mrclam(path: str | Path, robots: tuple[int, ...] = ROBOT_SUBJECTS) -> MrclamDataset:
    """Read an MRCLAM directory (raw or resampled layout) for the listed robots."""
    root = Path(path)
    if not root.is_dir():
        raise FileNotFoundError(f"MRCLAM directory not found: {root}")
    for robot in robots:
        if robot not in ROBOT_SUBJECTS:
            raise ValueError(f"robot {robot} is not one of {ROBOT_SUBJECTS}")
    layout = detect_layout(root)
    barcodes = _read_table(root / "Barcodes.dat", 2)
    barcode_to_subject = {int(b): int(s) for s, b in np.rint(barcodes).astype(np.int64)}
    landmark_table = _read_table(root / "Landmark_Groundtruth.dat", 5)
    number = _dataset_number(root)
    logs: dict[int, RobotLog] = {}
    for robot in robots:
        odometry = _read_table(root / f"Robot{robot}_Odometry.dat", 3)
        odometry = odometry[np.argsort(odometry[:, 0], kind="stable")]
        measurements, dropped = _sightings(
            _read_table(root / f"Robot{robot}_Measurement.dat", 4), barcode_to_subject
        )
        is_robot = np.isin(measurements[:, 1], ROBOT_SUBJECTS)
        groundtruth = _read_table(root / f"Robot{robot}_Groundtruth.dat", 4)
        groundtruth = groundtruth[np.argsort(groundtruth[:, 0], kind="stable")]
        logs[robot] = RobotLog(
            robot=robot,
            odometry_t_ns=_seconds_to_ns(odometry[:, 0]),
            odometry_v_mps=odometry[:, 1].copy(),
            odometry_omega_radps=odometry[:, 2].copy(),
            landmarks=_range_bearing(measurements[~is_robot]),
            robot_sightings=_range_bearing(measurements[is_robot]),
            groundtruth_t_ns=_seconds_to_ns(groundtruth[:, 0]),
            groundtruth_pose=groundtruth[:, 1:4].copy(),
            dropped_unknown_barcodes=dropped,
        )
    return MrclamDataset(
        path=root,
        layout=layout,
        dataset_number=number,
        barcode_to_subject=barcode_to_subject,
        landmark_subject=np.rint(landmark_table[:, 0]).astype(np.int64),
        landmark_position_m=landmark_table[:, 1:3].copy(),
        landmark_sd_m=landmark_table[:, 3:5].copy(),
        robots=logs,
        landmark_label_swap=_KNOWN_LABEL_SWAPS.get(number) if number is not None else None,
    )
