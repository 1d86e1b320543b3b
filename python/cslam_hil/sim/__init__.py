"""The harbour simulator: a world, boats on trajectories, sensor models, wire encoders.

``build_scenario`` gives seeded ground truth and every sensor's readings; the encoders in
:mod:`cslam_hil.sim.encoders` turn readings into the bytes the real devices send, and
:mod:`cslam_hil.sim.rig` plays them through the drivers' emulators into ptys and sockets,
so everything downstream reads them with the real drivers.
"""

from cslam_hil.runtime.geodesy import LocalTangentPlane
from cslam_hil.sim.scenario import (
    Scenario,
    ScenarioOptions,
    SimVehicle,
    build_scenario,
    truth_document,
    write_truth,
)
from cslam_hil.sim.trajectories import Path, Truth, around_barge, follow_path, lawnmower
from cslam_hil.sim.world import Barge, Circle, Feature, HarbourWorld, harbour_world

__all__ = [
    "Barge",
    "Circle",
    "Feature",
    "HarbourWorld",
    "LocalTangentPlane",
    "Path",
    "Scenario",
    "ScenarioOptions",
    "SimVehicle",
    "Truth",
    "around_barge",
    "build_scenario",
    "follow_path",
    "harbour_world",
    "lawnmower",
    "truth_document",
    "write_truth",
]
