"""The fusion node role: closed sub-maps from every boat -> the CLSF global map -> origins back.

At each fusion the node receives every participating boat's closed sub-map (its state in
the sub-map frame with the full covariance, see :class:`ClosedSubmap`) and fuses them one
boat at a time into the global map (:class:`cslam_hil.core.Clsf`): features of the sub-map
are associated with the global map by the gated test (JCBB among competing candidates),
duplicates become constraints, new features are appended, and the vehicle's next sub-map
origin (its pose at the close) is estimated jointly with the map. What goes back to each
boat is that origin and its covariance, as a link event for
:meth:`~cslam_hil.runtime.boat_core.BoatCore.on_link`; the boat keeps running its local
filter undisturbed, and its published global pose is the fused origin composed with it.

Every boat's first sub-map must be opened in the global frame itself (the local tangent
plane's origin, known exactly): the estimator does that when a GPS is configured, and the
node starts every vehicle's origin there. No I/O here beyond the optional recorder.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from cslam_hil.core.clsf import Clsf, FusionOptions, LocalMap
from cslam_hil.messages import ClosedSubmap, OriginEvent
from cslam_hil.recording import McapRecorder
from cslam_hil.recording.schemas import scene_update_features

__all__ = ["FusionNode", "FusionNodeOptions"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class FusionNodeOptions:
    """When and how the node fuses."""

    period_s: float = 5.0
    """Fuse every this often, seconds."""
    first_s: float = 60.0
    """First fusion this long after the start, seconds (a first sub-map taking GNSS spans
    the GNSS period: a later sub-map's frame is not the global one)."""
    fusion: FusionOptions = field(default_factory=lambda: FusionOptions(association="gated"))
    """The CLSF constraint update and association (cslam_hil.core.FusionOptions)."""

    def validate(self) -> None:
        if not self.period_s > 0:
            raise ValueError("period_s must be > 0")
        if self.first_s < 0:
            raise ValueError("first_s must be >= 0")
        self.fusion.validate()


class FusionNode:
    """See the module docstring; ``vehicles`` maps names to vehicle ids."""

    def __init__(
        self,
        vehicles: dict[str, int],
        options: FusionNodeOptions | None = None,
        recorder: McapRecorder | None = None,
    ) -> None:
        self.options = options or FusionNodeOptions()
        self.options.validate()
        self.vehicles = dict(vehicles)
        self.clsf = Clsf(self.options.fusion)
        for vid in self.vehicles.values():
            self.clsf.add_vehicle(vid, np.zeros(3), np.zeros((3, 3)))
        self.recorder = recorder
        self.events: list[dict[str, Any]] = []
        self._next_ns: int | None = None

    def add_vehicle(
        self, name: str, vehicle_id: int, origin: FloatArray, covariance: FloatArray
    ) -> None:
        """Register a vehicle whose current sub-map starts at ``origin`` (ENU) with this
        covariance: a node that hears of a boat only from its sub-maps takes the first
        one's own origin estimate (exact, zero covariance, for a sub-map opened on GNSS)."""
        if name in self.vehicles:
            raise ValueError(f"vehicle {name!r} is already registered")
        P = np.asarray(covariance, dtype=np.float64).reshape(3, 3)
        self.clsf.add_vehicle(vehicle_id, np.asarray(origin, dtype=np.float64), 0.5 * (P + P.T))
        self.vehicles[name] = vehicle_id

    def due(self, elapsed_ns: int) -> bool:
        """True when a fusion is due ``elapsed_ns`` after the start (then schedules the next)."""
        if self._next_ns is None:
            self._next_ns = max(int(self.options.first_s * 1e9), int(self.options.period_s * 1e9))
        if elapsed_ns < self._next_ns:
            return False
        self._next_ns += int(self.options.period_s * 1e9)
        return True

    def skip_first_delay(self) -> None:
        """Fuse next ``period_s`` after the start, not ``first_s``: a node resumed from a log
        takes over a fleet whose sub-maps are already past the GNSS period."""
        self._next_ns = int(self.options.period_s * 1e9)

    def fuse(
        self, closed: dict[str, ClosedSubmap], utc_ns: int, round: int | None = None
    ) -> dict[str, OriginEvent]:
        """Fuse the closed sub-maps (by vehicle name); the origin event for each boat.
        ``round`` (the link's fusion round, when there is one) goes into the summary with
        each fused sub-map's sequence, so that a log can be re-fused exactly."""
        if not closed:
            return {}
        parts = []
        names = [n for n in self.vehicles if n in closed]  # fleet order: deterministic
        for name in names:
            c = closed[name]
            n = len(c.feature_ids)
            lm = LocalMap.from_filter_state(
                self.vehicles[name],
                c.state_array,
                c.covariance_array,
                np.full(n, -1, dtype=np.int64),  # unlabelled: gated association
                c.vehicle_state_dim,
                keep=np.asarray(c.feature_confirmed or (True,) * n, dtype=bool),
            )
            parts.append(self.clsf.fuse([lm]))
        replies: dict[str, OriginEvent] = {}
        for name in names:
            o, P = self.clsf.origin(self.vehicles[name])
            ox, oy, oyaw = o.tolist()
            replies[name] = OriginEvent(
                submap=closed[name].sequence + 1,
                origin=(ox, oy, oyaw),
                covariance=tuple((0.5 * (P + P.T)).reshape(-1).tolist()),
            )
        event = {
            "t_ns": utc_ns,
            "vehicles": names,
            "sequences": [closed[n].sequence for n in names],
            "duplicates_found": sum(p.duplicates_found for p in parts),
            "features_added": sum(p.features_added for p in parts),
            "global_features": parts[-1].global_features,
            "max_constraint_chi2": max(p.max_constraint_chi2 for p in parts),
            "trace_reduction": sum(p.trace_reduction for p in parts),
            "position_trace_before_m2": [p.position_trace_before_m2[0] for p in parts],
            "position_trace_after_m2": [p.position_trace_after_m2[0] for p in parts],
            "elapsed_s": sum(p.elapsed_s for p in parts),
        }
        if round is not None:
            event["round"] = round
        self.events.append(event)
        if self.recorder is not None:
            self._record(event, utc_ns)
        return replies

    def global_features(self) -> list[tuple[FloatArray, FloatArray]]:
        x, P = self.clsf.state, self.clsf.covariance
        out = []
        for k in range(self.clsf.num_features):
            i = self.clsf.feature_index(k)
            out.append((x[i : i + 2].copy(), P[i : i + 2, i : i + 2].copy()))
        return out

    def _record(self, event: dict[str, Any], utc_ns: int) -> None:
        assert self.recorder is not None
        feats = [(float(p[0]), float(p[1]), c.tolist()) for p, c in self.global_features()]
        rec = self.recorder
        rec.write_json("/fusion/summary", "cslam.Message", event, utc_ns)
        rec.write_json(
            "/fusion/map",
            "cslam.Message",
            {
                "t_ns": utc_ns,
                "label": "global",
                "features": [{"x_m": x, "y_m": y, "P_xy_m2": c} for x, y, c in feats],
            },
            utc_ns,
        )
        rec.write_view(
            "/fusion/map_scene",
            "foxglove.SceneUpdate",
            scene_update_features(utc_ns, "enu", "global_map", feats),
            utc_ns,
        )
