"""A seeded scenario: the harbour, N boats on their paths, every sensor's readings, truth.

``build_scenario`` is deterministic in its arguments: the same seed gives the same world
jitter, trajectories, noise, dropouts and outages, reading for reading. Each vehicle and
each sensor draws from its own child generator (``numpy.random.SeedSequence.spawn``), so
adding a boat or a sensor does not change the others' noise.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import numpy.typing as npt

from cslam_hil.runtime.geodesy import LocalTangentPlane
from cslam_hil.sim.sensors import (
    DvlModel,
    DvlReading,
    FogModel,
    FogReading,
    GpsModel,
    GpsReading,
    HeadingModel,
    HeadingReading,
    LaserModel,
    LaserReading,
)
from cslam_hil.sim.trajectories import Path, Truth, around_barge, follow_path, lawnmower
from cslam_hil.sim.world import HarbourWorld, harbour_world

__all__ = ["Scenario", "ScenarioOptions", "SimVehicle", "build_scenario", "write_truth"]

# 2026-06-15T09:00:00Z: the sim clock's zero, so NMEA and device clocks carry real dates.
GEOID_SEPARATION_M = 49.6
FloatArray = npt.NDArray[np.float64]
DEFAULT_START_UTC_NS = 1_781_514_000 * 1_000_000_000


@dataclass(frozen=True, slots=True)
class ScenarioOptions:
    """What to simulate."""

    n_vehicles: int = 2  # boats, named boat1..boatN
    duration_s: float = 300.0  # length of the mission
    seed: int = 1  # drives everything random
    clutter: bool = True  # the pier: a row of piles (features where boat 2 starts)
    current_enu_mps: tuple[float, float] = (0.12, -0.07)  # tidal current, east/north
    laser_sees_other_boats: bool = True  # boats occlude and appear in each other's scans
    start_utc_ns: int = DEFAULT_START_UTC_NS
    gps: GpsModel = field(default_factory=GpsModel)
    dvl: DvlModel = field(default_factory=DvlModel)
    fog: FogModel = field(default_factory=FogModel)
    heading: HeadingModel = field(default_factory=HeadingModel)
    laser: LaserModel = field(default_factory=LaserModel)

    def validate(self) -> None:
        if not 1 <= self.n_vehicles <= 8:
            raise ValueError(f"n_vehicles must be in 1..8, got {self.n_vehicles}")
        if not 5.0 <= self.duration_s <= 7200.0:
            raise ValueError(f"duration_s must be in [5, 7200], got {self.duration_s}")
        if self.seed < 0:
            raise ValueError(f"seed must be non-negative, got {self.seed}")


@dataclass(frozen=True)
class SimVehicle:
    """One boat: its path, its ground truth and every sensor's readings."""

    name: str
    path: Path
    truth: Truth
    gps: list[GpsReading]
    dvl: list[DvlReading]
    fog: list[FogReading]
    heading: list[HeadingReading]
    laser: list[LaserReading]


@dataclass(frozen=True)
class Scenario:
    options: ScenarioOptions
    world: HarbourWorld
    ltp: LocalTangentPlane
    vehicles: list[SimVehicle]

    def vehicle(self, name: str) -> SimVehicle:
        for v in self.vehicles:
            if v.name == name:
                return v
        raise KeyError(name)


def _joining(
    world: HarbourWorld, loop: Path, approach_local: list[tuple[float, float]], laps: int
) -> Path:
    """An open path: a transit along ``approach_local`` (barge frame) to the nearest vertex
    of ``loop``, then ``laps`` times round the loop: a boat that joins the survey from afar."""
    approach = _barge_frame(world, approach_local)
    w = loop.waypoints_enu_m
    k = int(np.argmin(np.hypot(*(w - approach[-1]).T)))
    ring = np.concatenate([w[k:], w[:k]])
    pts = [*approach, *np.tile(ring, (laps, 1)), ring[0]]
    return Path(np.asarray(pts), closed=False)


def _barge_frame(world: HarbourWorld, pts: list[tuple[float, float]]) -> FloatArray:
    """Points given in the barge's frame (along, across) in ENU."""
    b = world.barge
    c, s = math.cos(b.yaw_rad), math.sin(b.yaw_rad)
    a = np.asarray(pts, dtype=float)
    out: FloatArray = np.stack([c * a[:, 0] - s * a[:, 1], s * a[:, 0] + c * a[:, 1]], axis=1)
    out += np.asarray(b.center_enu_m)
    return out


def _plan(world: HarbourWorld, i: int, duration_s: float) -> tuple[Path, float]:
    """Path and starting arc of the i-th boat.

    The two-boat mission swaps work areas, which is where sharing maps pays: boat 1 starts
    circling the barge close in (mapping it while it has GNSS), then after a lap
    leaves for the pier and circles the pier piles; boat 2 starts at the pier (mapping the
    piles with GNSS) and joins the barge survey, circling it farther out the other way, as the
    seed paper's two boats did. Further boats run survey legs and a middle loop.
    """
    inner = around_barge(world, 9.0, clockwise=False)
    outer = around_barge(world, 16.0, clockwise=True)
    pier_loop = _barge_frame(
        world, [(-42.0, -22.0), (-88.0, -22.0), (-88.0, -38.0), (-42.0, -38.0)]
    )
    laps = int(duration_s * 2.0 / 100.0) + 2
    w = inner.waypoints_enu_m
    boat1 = np.concatenate([w[2:], w[:6], np.tile(pier_loop, (laps, 1))])
    plans: list[tuple[Path, float]] = [
        (Path(boat1, closed=False), 0.0),
        (_joining(world, outer, [(-95.0, -43.0), (-35.0, -43.0)], laps), 0.0),
        (lawnmower((-30.0, -40.0), math.radians(20.0), 60.0, 8.0, 4), 0.0),
        (around_barge(world, 12.5, clockwise=True), 0.5 * inner.length_m()),
    ]
    path, start = plans[i % len(plans)]
    if i >= len(plans):  # more boats than patterns: same pattern, later phase
        start += 0.5 * path.length_m() * (i // len(plans))
    return path, start


def build_scenario(options: ScenarioOptions | None = None) -> Scenario:
    opts = options or ScenarioOptions()
    opts.validate()
    root = np.random.SeedSequence(opts.seed)
    world_seq, *vehicle_seqs = root.spawn(1 + opts.n_vehicles)
    world = harbour_world(np.random.default_rng(world_seq), clutter=opts.clutter)
    # The frame sits at mean sea level: the ellipsoid height of the geoid there (49.6 m).
    ltp = LocalTangentPlane(world.origin_lat_deg, world.origin_lon_deg, GEOID_SEPARATION_M)
    truths: list[tuple[str, Path, Truth, list[np.random.Generator]]] = []
    for i, seq in enumerate(vehicle_seqs):
        gens = [np.random.default_rng(s) for s in seq.spawn(6)]
        path, start = _plan(world, i, opts.duration_s)
        truth = follow_path(
            path,
            duration_s=opts.duration_s,
            rng=gens[0],
            start_arc_m=start,
            current_enu_mps=opts.current_enu_mps,
        )
        truths.append((f"boat{i + 1}", path, truth, gens))
    vehicles = []
    for name, path, truth, gens in truths:
        others = [t for n, _, t, _ in truths if n != name] if opts.laser_sees_other_boats else []
        vehicles.append(
            SimVehicle(
                name=name,
                path=path,
                truth=truth,
                gps=opts.gps.simulate(truth, ltp, gens[1]),
                dvl=opts.dvl.simulate(truth, world, gens[2]),
                fog=opts.fog.simulate(truth, gens[3]),
                heading=opts.heading.simulate(truth, gens[4]),
                laser=opts.laser.simulate(truth, world, gens[5], others),
            )
        )
    return Scenario(options=opts, world=world, ltp=ltp, vehicles=vehicles)


def truth_document(scenario: Scenario, decimate: int = 10) -> dict[str, Any]:
    """Ground truth as a JSON-ready document (the ``--truth`` file of ``cslam-hil analyze``).

    Times are UTC nanoseconds (the same clock as MCAP log times of a demo run), positions
    ENU metres in the frame of ``origin``.
    """
    start = scenario.options.start_utc_ns
    vehicles = {}
    for v in scenario.vehicles:
        tr = v.truth
        sl = slice(None, None, decimate)
        vehicles[v.name] = {
            "t_ns": [int(t) + start for t in tr.t_ns[sl]],
            "x_m": [round(float(a), 4) for a in tr.x_m[sl]],
            "y_m": [round(float(a), 4) for a in tr.y_m[sl]],
            "yaw_rad": [round(float(a), 6) for a in tr.yaw_rad[sl]],
        }
    return {
        "format": "cslam-hil-truth/1",
        "frame": "ENU",
        "origin": {"lat_deg": scenario.ltp.lat_deg, "lon_deg": scenario.ltp.lon_deg},
        "seed": scenario.options.seed,
        "vehicles": vehicles,
        "features": [
            {"id": f.feature_id, "name": f.name, "kind": f.kind, "x_m": f.x_m, "y_m": f.y_m}
            for f in scenario.world.features()
        ],
    }


def write_truth(scenario: Scenario, path: FsPath, decimate: int = 10) -> None:
    path.write_text(json.dumps(truth_document(scenario, decimate)))
