"""The in-process fleet of the demo: each boat's EKF-SLAM, CLSF fusion, and the logs.

Each boat runs two estimators on the same decoded messages:

- ``single``: plain EKF-SLAM in the global frame from start to end (no fusion): the
  baseline of the seed paper.
- ``clsf``: the boat's local sub-map filter of the Constrained Local Sub-map Filter. Its
  first sub-map is opened in the global frame G (origin the identity, known exactly), so
  GNSS updates apply directly while GNSS is given; at every fusion all boats' sub-maps are
  fused into the global map (gated association, JCBB among competing candidates) and each
  boat restarts a sub-map at its fused pose. Its pose in G is ``o_i (+) x_v`` with the
  covariance from the global origin and the local filter.

Both get the FOG yaw rate (Earth's rate removed), the DVL bottom-track velocity (ship axes
to body axes), GNSS fixes and gyrocompass heading for the first ``gps_withheld_after_s``
seconds only (then GNSS is kept for scoring), and range-bearing features extracted from each
laser scan by the core's laser feature extractor (unknown association).

The boats share this process and an in-memory link (a function call): the inter-vehicle
link is a separate issue; sensors still reach these estimators only through the emulators
and the real drivers (:mod:`cslam_hil.sim.rig`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from cslam_hil.core.clsf import Clsf, FusionOptions, LocalMap
from cslam_hil.core.ekf import EkfSlam, EkfSlamOptions
from cslam_hil.core.laser_features import LaserFeatureOptions, extract_laser_features
from cslam_hil.messages import (
    DvlFrame,
    DvlVelocity,
    GpsErrorEstimate,
    GpsFix,
    Heading,
    ImuSample,
    LaserScan,
    Message,
)
from cslam_hil.recording.rawchunk import RAW_ENCODING, encode_raw
from cslam_hil.recording.schemas import location_fix, pose_in_frame, scene_update_features
from cslam_hil.recording.writer import McapRecorder
from cslam_hil.sim.geodesy import LocalTangentPlane

__all__ = ["BoatEstimators", "Fleet", "FleetOptions"]

EARTH_RATE_RADPS = 7.2921150e-5
FloatArray = npt.NDArray[np.float64]


def _default_ekf() -> EkfSlamOptions:
    return EkfSlamOptions(
        # The simulated DVL: 8 mm/s at 5 Hz (3.6 mm/s/sqrt(Hz)) plus an unmodelled 0.3 % scale
        # error; the FOG: 0.012 deg/sqrt(h) ARW plus an uncompensated turn-on bias. Densities
        # a few times those, so the filters stay consistent with the unmodelled errors.
        velocity_u_noise_density=0.01,
        velocity_v_noise_density=0.01,
        yaw_rate_noise_density=2e-4,
        dropout_velocity_noise_density=0.3,
        input_timeout_s=0.5,
        association="jcbb",
        range_sigma_m=0.15,
        bearing_sigma_rad=0.015,
        promote_after_observations=3,
        delete_after_misses=4,
        max_range_m=19.0,
        min_range_m=0.5,
        field_of_view_rad=math.radians(260.0),
    )


@dataclass(frozen=True)
class FleetOptions:
    """How the fleet estimates; the defaults match the simulated sensors' data sheets."""

    gps_withheld_after_s: float = 60.0  # GNSS and heading go to the estimators until then
    fusion_period_s: float = 5.0  # CLSF fuses all boats' sub-maps this often
    output_period_s: float = 0.2  # estimates are logged this often
    compensate_earth_rate: bool = True  # remove Omega sin(lat) from the FOG's z rate
    gps_uere_m: float = 1.0  # sigma = HDOP x UERE when no GST came with the fix
    gps_sigma_floor_m: float = 0.03
    # GNSS errors wander over minutes; fixes 1 s apart are not independent, and a filter fed
    # all of them believes the average far too much. One fix per this period is used.
    gps_update_period_s: float = 5.0
    heading_sigma_rad: float = math.radians(1.0)
    range_sigma_m: float = 0.15  # laser feature noise handed to the filters (model errors
    bearing_sigma_rad: float = 0.015  # included: circle model, corner fit)
    ekf: EkfSlamOptions = field(default_factory=_default_ekf)
    laser: LaserFeatureOptions = field(
        default_factory=lambda: LaserFeatureOptions(max_range_m=19.5, range_sigma_m=0.02)
    )
    fusion: FusionOptions = field(default_factory=lambda: FusionOptions(association="gated"))

    def validate(self) -> None:
        if self.fusion_period_s <= 0 or self.output_period_s <= 0:
            raise ValueError("fusion_period_s and output_period_s must be positive")
        if self.gps_withheld_after_s < 0:
            raise ValueError("gps_withheld_after_s must be >= 0")
        self.ekf.validate()
        self.fusion.validate()


@dataclass
class BoatEstimators:
    name: str
    vehicle_id: int
    single: EkfSlam | None = None
    local: EkfSlam | None = None
    gps_sigma_m: float | None = None
    pending_fix: tuple[int, float, float, float] | None = None  # t, e, n, sigma
    heading: tuple[int, float] | None = None  # t, yaw
    submap: int = 0
    counts: dict[str, int] = field(default_factory=dict)
    last_output_ns: int = -(10**18)
    last_gps_ns: int = -(10**18)
    velocity_body_mps: tuple[float, float] = (0.0, 0.0)

    def count(self, key: str, n: int = 1) -> None:
        self.counts[key] = self.counts.get(key, 0) + n

    @property
    def ready(self) -> bool:
        return self.single is not None and self.local is not None


class Fleet:
    """N boats' estimators, the CLSF global map, and one MCAP recorder per boat."""

    def __init__(
        self,
        names: list[str],
        ltp: LocalTangentPlane,
        options: FleetOptions | None = None,
        recorders: dict[str, McapRecorder] | None = None,
        start_utc_ns: int = 0,
    ) -> None:
        self.options = options or FleetOptions()
        self.options.validate()
        self.ltp = ltp
        self.start_utc_ns = start_utc_ns
        self.boats = {n: BoatEstimators(n, i + 1) for i, n in enumerate(names)}
        self.clsf = Clsf(self.options.fusion)
        for b in self.boats.values():
            self.clsf.add_vehicle(b.vehicle_id, np.zeros(3), np.zeros((3, 3)))
        self.recorders = recorders or {}
        self.fusions: list[dict[str, Any]] = []
        self.earth_rate_radps = (
            EARTH_RATE_RADPS * math.sin(math.radians(ltp.lat0_deg))
            if self.options.compensate_earth_rate
            else 0.0
        )
        self._withheld_ns = int(self.options.gps_withheld_after_s * 1e9)
        # The first sub-map lives in G and takes GNSS directly, so it spans the GNSS period:
        # the first fusion is when GNSS is withheld (a later sub-map's frame is not G, and a
        # GNSS fix in it would need the uncertain origin, correlations the local filter lacks).
        self._next_fusion_ns = max(self._withheld_ns, int(self.options.fusion_period_s * 1e9))

    # --- messages --------------------------------------------------------------------------

    def _filters(self, b: BoatEstimators) -> tuple[EkfSlam, ...]:
        return tuple(f for f in (b.single, b.local) if f is not None)

    def handle(self, vehicle: str, m: Message) -> None:
        b = self.boats[vehicle]
        t = m.host_mono_ns
        rec = self.recorders.get(vehicle)
        if isinstance(m, ImuSample):
            if m.angular_rate_radps is not None:
                r = m.angular_rate_radps[2] - self.earth_rate_radps
                for f in self._filters(b):
                    f.set_yaw_rate(t, r, bool(m.gyro_valid[2]))
                b.count("fog")
        elif isinstance(m, DvlVelocity):
            u, v, ok = 0.0, 0.0, False
            if m.valid and m.velocity_mps is not None and m.frame is DvlFrame.SHIP:
                u, v, ok = m.velocity_mps[1], -m.velocity_mps[0], True
                b.velocity_body_mps = (u, v)
            for f in self._filters(b):
                f.set_velocity(t, u, v, ok)
            b.count("dvl" if ok else "dvl_invalid")
        elif isinstance(m, GpsErrorEstimate):
            if m.std_lat_m is not None and m.std_lon_m is not None:
                b.gps_sigma_m = max(
                    self.options.gps_sigma_floor_m, math.hypot(m.std_lat_m, m.std_lon_m) / 1.4142
                )
        elif isinstance(m, GpsFix):
            if m.sentence != "GGA" or not m.valid or m.lat_deg is None or m.lon_deg is None:
                return
            e, n, _ = self.ltp.to_enu(m.lat_deg, m.lon_deg, 0.0)
            # Sentences arrive after the epoch they describe; the epoch (UTC) is known once
            # the receiver has sent its date.
            epoch_utc = m.device_ns if m.device_ns is not None else m.host_utc_ns
            latency_s = min(max((m.host_utc_ns - epoch_utc) * 1e-9, 0.0), 0.5)
            if m.std_east_m is not None and m.std_north_m is not None:
                sigma = max(
                    self.options.gps_sigma_floor_m, math.hypot(m.std_east_m, m.std_north_m) / 1.4142
                )
            elif b.gps_sigma_m is not None:
                sigma = b.gps_sigma_m
            else:
                sigma = max(
                    self.options.gps_sigma_floor_m, (m.hdop or 2.0) * self.options.gps_uere_m
                )
            if rec is not None:
                rec.write_json(
                    f"/{vehicle}/gps/fix",
                    "foxglove.LocationFix",
                    location_fix(
                        epoch_utc,
                        "enu",
                        m.lat_deg,
                        m.lon_deg,
                        m.alt_msl_m,
                        sigma,
                        sigma,
                        2 * sigma,
                    ),
                    self.start_utc_ns + t,
                )
            if t >= self._withheld_ns:
                b.count("gps_withheld")
                return
            if not b.ready:
                b.pending_fix = (t, float(e), float(n), sigma)
                self._try_init(b)
                return
            if t - b.last_gps_ns < int(self.options.gps_update_period_s * 1e9) - 1_000_000:
                b.count("gps_skipped")
                return
            b.last_gps_ns = t
            for f in self._filters(b):
                f.advance_to(t)
            cov = np.eye(2) * sigma * sigma
            assert b.single is not None
            assert b.local is not None
            res_single = b.single.update_gps(self._ahead(b, b.single, e, n, latency_s), cov)
            if b.submap == 0:  # GNSS is in G: only the first sub-map takes it
                b.local.update_gps(self._ahead(b, b.local, e, n, latency_s), cov)
            b.count("gps_accepted" if res_single and res_single.accepted else "gps_rejected")
        elif isinstance(m, Heading):
            if m.yaw_enu_rad is None or not m.valid:
                return
            if t >= self._withheld_ns:
                return
            b.heading = (t, m.yaw_enu_rad)
            if not b.ready:
                self._try_init(b)
                return
            var = self.options.heading_sigma_rad**2
            for f in self._filters(b):
                f.advance_to(t)
            if b.single is not None:
                b.single.update_heading(m.yaw_enu_rad, var)
            if b.local is not None and b.submap == 0:
                b.local.update_heading(m.yaw_enu_rad, var)
            b.count("heading")
        elif isinstance(m, LaserScan):
            if not b.ready:
                return
            feats = extract_laser_features(m.ranges_m, m.angles_rad, self.options.laser)
            z, _ = feats.range_bearing()
            b.count("scans")
            if z.shape[0] == 0:
                return
            R = np.diag([self.options.range_sigma_m**2, self.options.bearing_sigma_rad**2])
            for f in self._filters(b):
                f.advance_to(t)
                outcomes = f.update_range_bearing(z, covariance=R)
                if f is b.single:
                    for o in outcomes:
                        b.count(f"rb_{o.reason}")
            b.count("features_observed", int(z.shape[0]))

    def _ahead(
        self, b: BoatEstimators, f: EkfSlam, e: float, n: float, latency_s: float
    ) -> tuple[float, float]:
        """The fix carried forward to the filter's time: where the antenna was ``latency_s``
        after the epoch, along the boat's current velocity (DVL) and heading (filter)."""
        u, v = b.velocity_body_mps
        yaw = float(f.pose[2])
        c, s = math.cos(yaw), math.sin(yaw)
        return e + (c * u - s * v) * latency_s, n + (s * u + c * v) * latency_s

    def _try_init(self, b: BoatEstimators) -> None:
        if b.pending_fix is None or b.heading is None:
            return
        t, e, n, sigma = b.pending_fix
        pose = np.array([e, n, b.heading[1]])
        cov = np.diag([sigma * sigma, sigma * sigma, self.options.heading_sigma_rad**2])
        b.single = EkfSlam(self.options.ekf, pose, cov, t)
        b.local = EkfSlam(self.options.ekf, pose, cov, t)
        b.count("initialized")

    # --- time ------------------------------------------------------------------------------

    def advance(self, t_ns: int) -> None:
        """Bring every filter to ``t_ns``; fuse and log when due."""
        for b in self.boats.values():
            for f in self._filters(b):
                f.advance_to(t_ns)
        if t_ns >= self._next_fusion_ns:
            self._next_fusion_ns += int(self.options.fusion_period_s * 1e9)
            self.fuse(t_ns)
        for b in self.boats.values():
            if b.ready and t_ns - b.last_output_ns >= int(self.options.output_period_s * 1e9):
                b.last_output_ns = t_ns
                self._output(b, t_ns)

    def local_map(self, b: BoatEstimators, with_features: bool) -> LocalMap:
        assert b.local is not None
        f = b.local
        if not with_features:
            return LocalMap.create(
                b.vehicle_id,
                f.pose,
                np.zeros(0, np.int64),
                np.zeros((0, 2)),
                f.pose_covariance,
            )
        ids = np.full(f.num_features, -1, dtype=np.int64)  # unlabelled: gated association
        return LocalMap.from_filter_state(
            b.vehicle_id,
            f.state,
            f.covariance,
            ids,
            f.vehicle_state_dim,
            keep=np.asarray(f.feature_confirmed, dtype=bool),
        )

    def global_pose(self, b: BoatEstimators) -> tuple[FloatArray, FloatArray]:
        return self.clsf.vehicle_global_pose(self.local_map(b, with_features=False))

    def fuse(self, t_ns: int) -> None:
        boats = [b for b in self.boats.values() if b.ready]
        if not boats:
            return
        # One boat at a time against the global map: each sub-map's features are associated
        # with everything fused before, including another boat's features of this round
        # (the constraint update itself is the same whichever subset is fused).
        parts = []
        for b in boats:
            parts.append(self.clsf.fuse([self.local_map(b, with_features=True)]))
            assert b.local is not None
            b.local.reset_submap()
            b.submap += 1
        s = parts[-1]
        event = {
            "t_ns": self.start_utc_ns + t_ns,
            "vehicles": [b.name for b in boats],
            "duplicates_found": sum(p.duplicates_found for p in parts),
            "features_added": sum(p.features_added for p in parts),
            "global_features": s.global_features,
            "max_constraint_chi2": max(p.max_constraint_chi2 for p in parts),
            "trace_reduction": sum(p.trace_reduction for p in parts),
            "position_trace_before_m2": [p.position_trace_before_m2[0] for p in parts],
            "position_trace_after_m2": [p.position_trace_after_m2[0] for p in parts],
            "elapsed_s": sum(p.elapsed_s for p in parts),
        }
        self.fusions.append(event)
        feats = self.global_features()
        doc = {
            "t_ns": self.start_utc_ns + t_ns,
            "label": "global",
            "features": [
                {"x_m": float(x), "y_m": float(y), "P_xy_m2": P.tolist()} for (x, y), P in feats
            ],
        }
        for rec in self.recorders.values():
            rec.write_json("/fusion/summary", "cslam.Message", event, self.start_utc_ns + t_ns)
            rec.write_json("/fusion/map", "cslam.Message", doc, self.start_utc_ns + t_ns)
            rec.write_json(
                "/fusion/map_scene",
                "foxglove.SceneUpdate",
                scene_update_features(
                    self.start_utc_ns + t_ns,
                    "enu",
                    "global_map",
                    [(float(x), float(y), P.tolist()) for (x, y), P in feats],
                ),
                self.start_utc_ns + t_ns,
            )

    def global_features(self) -> list[tuple[FloatArray, FloatArray]]:
        x = self.clsf.state
        P = self.clsf.covariance
        out = []
        for k in range(self.clsf.num_features):
            i = self.clsf.feature_index(k)
            out.append((x[i : i + 2].copy(), P[i : i + 2, i : i + 2].copy()))
        return out

    def _output(self, b: BoatEstimators, t_ns: int) -> None:
        rec = self.recorders.get(b.name)
        if rec is None:
            return
        utc = self.start_utc_ns + t_ns
        assert b.single is not None
        assert b.local is not None
        for label, pose, cov, nfeat in (
            ("single", b.single.pose, b.single.pose_covariance, b.single.num_features),
            ("clsf", *self.global_pose(b), b.local.num_features),
        ):
            rec.write_json(
                f"/{b.name}/estimate/{label}",
                "cslam.Estimate",
                {
                    "time_ns": utc,
                    "vehicle": b.name,
                    "label": label,
                    "submap": b.submap if label == "clsf" else 0,
                    "pose_global": [float(v) for v in pose],
                    "covariance_pose": [float(v) for v in np.asarray(cov).reshape(-1)],
                    "num_features": int(nfeat),
                    "degraded": t_ns >= self._withheld_ns,
                },
                utc,
            )
            if label == "clsf":
                rec.write_json(
                    f"/{b.name}/pose",
                    "foxglove.PoseInFrame",
                    pose_in_frame(utc, "enu", float(pose[0]), float(pose[1]), float(pose[2])),
                    utc,
                )

    def record_raw(self, vehicle: str, sensor: str, utc_ns: int, data: bytes) -> None:
        rec = self.recorders.get(vehicle)
        if rec is None:
            return
        # The runtime's raw record (recording/rawchunk.py), so `replay` and any re-parse read
        # the demo's raw channels exactly as a boat daemon's.
        rec.write(
            f"/{vehicle}/raw/{sensor}",
            "",
            encode_raw("data", utc_ns - self.start_utc_ns, utc_ns, data),
            log_time_ns=utc_ns,
            message_encoding=RAW_ENCODING,
        )
