"""Wrong loop closures injected into a finished session's graph, replayed through the back end.

The check behind "a wrong closure must never bend the map": take the graph a session built
(its odometry edges and accepted loop edges), add a fraction of closures between random
keyframes with random transforms but a real closure's information (so they are as confident
as the true ones), and replay everything in keyframe order through :class:`SessionBackEnd`,
as the pipeline would have seen it online. The result is compared with the clean graph's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cslam_hil.core.se2 import compose
from cslam_hil.graphslam.pipeline import BackEndOptions, SessionBackEnd
from cslam_hil.graphslam.result import GraphSlamResult

__all__ = ["InjectionResult", "inject_wrong_closures"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class InjectionResult:
    poses: FloatArray  # (K, 3) the replayed graph's final keyframe poses
    wrong_edges: frozenset[int]  # edge indices of the injected closures
    switched_off: frozenset[int]  # loop edges the back end's final solve switched off
    true_loops: int  # loop edges replayed from the clean graph
    rms_xy_m: float  # RMS position difference from the clean graph's poses

    @property
    def wrong_kept(self) -> int:
        """Injected closures still active at the end (0 is the goal)."""
        return len(self.wrong_edges - self.switched_off)


def inject_wrong_closures(
    clean: GraphSlamResult,
    fraction: float = 0.1,
    seed: int = 7,
    options: BackEndOptions | None = None,
    max_offset_m: float = 3.0,
    at_least: int = 3,
) -> InjectionResult:
    """Replays ``clean``'s graph with ``max(at_least, ceil(fraction * loops))`` wrong
    closures: keyframe pairs at least 20 keyframes apart, translations uniform within
    +- ``max_offset_m``, headings uniform. Raises ValueError on a graph without keyframes."""
    k = clean.num_keyframes
    if k < 40:
        raise ValueError(f"need at least 40 keyframes to inject closures, got {k}")
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"fraction must be in [0, 1], got {fraction}")
    rng = np.random.default_rng(seed)
    loops = [e for e in clean.edges if e.kind == "loop" and e.active]
    infos = [e.information for e in loops] or [np.diag([100.0, 100.0, 1000.0])]
    count = max(at_least, math.ceil(fraction * len(loops)))
    by_to: dict[int, list[tuple[int, FloatArray, FloatArray, bool]]] = {}
    for e in loops:
        by_to.setdefault(e.to_kf, []).append((e.from_kf, e.measurement, e.information, True))
    for _ in range(count):
        i = int(rng.integers(0, k - 30))
        j = int(rng.integers(i + 20, k))
        z = np.array(
            [
                rng.uniform(-max_offset_m, max_offset_m),
                rng.uniform(-max_offset_m, max_offset_m),
                rng.uniform(-math.pi, math.pi),
            ]
        )
        by_to.setdefault(j, []).append((i, z, infos[int(rng.integers(len(infos)))], False))
    backend = SessionBackEnd(options or BackEndOptions())
    pose = np.asarray(clean.odometry_poses[0], dtype=np.float64)
    backend.add_keyframe(pose, None, None)
    poses = pose.reshape(1, 3)
    wrong: set[int] = set()
    for e in (e for e in clean.edges if e.kind == "odometry"):
        backend.add_keyframe(compose(poses[-1], e.measurement), e.measurement, e.information)
        arriving = by_to.get(e.to_kf, [])
        for i, z, info, true in arriving:
            edge = backend.add_loop(i, e.to_kf, z, info)
            if not true:
                wrong.add(edge)
        poses = backend.update(bool(arriving))
    switched = backend.finish()
    final = backend.poses()
    rms = float(np.sqrt(np.mean(np.sum((final[:, :2] - clean.poses[:, :2]) ** 2, axis=1))))
    return InjectionResult(final, frozenset(wrong), frozenset(switched), len(loops), rms)
