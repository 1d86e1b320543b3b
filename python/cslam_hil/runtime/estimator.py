"""The boat's estimator: decoded messages -> the local EKF-SLAM sub-map, sub-map policy.

The local filter (:class:`cslam_hil.core.EkfSlam`) runs in the frame of the current sub-map,
anchored at the vehicle's pose when the sub-map opened (zero uncertainty there, as CLSF
requires). This class holds that sub-map's *origin* in the local tangent plane (ENU) with its
covariance, converts every measurement into the sub-map frame and every estimate back out:

- GPS fixes: geodetic -> ENU (:class:`LocalTangentPlane`) -> sub-map frame; the origin's
  uncertainty is added to the measurement covariance (to first order, through the Jacobian
  of ``(-) o (+) z``), the antenna lever arm is the filter's own option.
- Headings: ENU yaw minus the origin yaw, with the origin's yaw variance added.
- DVL velocity: to body axes (x forward, y port) by the message's frame and the mount yaw,
  lever arm removed with the latest yaw rate.
- FOG yaw rate (or KVH delta angles at the configured rate): the z axis, sensor upright,
  Earth's rate removed when the sensor says so (``remove_earth_rate``).
- Laser scans (and Velodyne slices): features extracted by the core, moved from the sensor
  to the body frame, one range-bearing update each with its own covariance.

Roles: a sensor feeds the filter only the kinds of message its ``role`` names (gps: fixes;
heading: headings and attitude yaw; yaw_rate: rates and IMU samples; velocity: DVL; laser:
scans and clouds; autopilot: fixes and attitude/heading; a gps with ``use_heading`` also its
true heading). Anything else it sends is counted as ``ignored_<kind>`` under its role: a
gyrocompass's 1 Hz NMEA ROT must not replace the FOG's rate. Magnetic headings (HDG, HDM)
are ignored: the declination is not known here. ``use_for_s`` withholds a sensor after
that long (counted as ``withheld``), ``use = false`` always.

Absolute updates (GPS, heading) are decimated to ``min_interval_s`` and their variance is
inflated for the time-correlated part of their error
(:meth:`VehicleEstimator.absolute_variance_factor` says why and how much).

Anchoring: with a GPS configured the first sub-map is the local tangent plane itself (origin
(0, 0, 0) with zero covariance) and the filter starts at the first usable fix (lever arm
removed) and the first heading (or the configured initial yaw), with their covariance. GPS
and heading updates in that sub-map are then exact: no origin uncertainty is added to them
(adding the anchoring fix's covariance to every later fix would count that one error again
at each update as if it were independent). Without GPS it opens at the first message, at
the origin (the origin's yaw from a heading or the configured initial yaw).

Sub-map policy: the sub-map closes when it is older than, has travelled farther than, or
holds more features than the configured limits; the closed sub-map (origin, local state and
full covariance) is returned for the link and the log, and a new one opens at the vehicle's
current global pose with the composed covariance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from cslam_hil import core
from cslam_hil.config import BoatConfig, SensorConfig
from cslam_hil.messages import (
    Attitude,
    ClosedSubmap,
    DvlFrame,
    DvlVelocity,
    FixQuality,
    GpsFix,
    Heading,
    HeadingReference,
    ImuSample,
    LaserScan,
    Message,
    PointCloud,
    YawRate,
)
from cslam_hil.runtime.geodesy import LocalTangentPlane

__all__ = ["Applied", "VehicleEstimator", "slice_cloud"]

FloatArray = npt.NDArray[np.float64]

_DEFAULT_GPS_STD_M = 5.0
_DEFAULT_HEADING_STD_DEG = 0.5
EARTH_RATE_RADPS = 7.2921150e-5  # IERS nominal mean angular velocity of the Earth
# Decimation slack: an update counts as min_interval_s after the last used one when it is at
# most this fraction early (the arrival-time stamps of a 1 Hz receiver jitter by a few ms).
_INTERVAL_SLACK = 0.05
# Quality ranking for ``min_fix_quality`` (GGA codes are not ordered by goodness).
_QUALITY_RANK = {
    FixQuality.GPS: 1,
    FixQuality.SIMULATION: 1,
    FixQuality.PPS: 2,
    FixQuality.DGPS: 2,
    FixQuality.RTK_FLOAT: 3,
    FixQuality.RTK_FIXED: 4,
}
_MIN_RANK = {1: 1, 2: 2, 3: 2, 4: 4, 5: 3}

# The estimator's kind of each message type, and the kinds each role may feed the filter.
_KIND_OF: dict[type[Message], str] = {
    GpsFix: "gps",
    Heading: "heading",
    Attitude: "heading",
    YawRate: "yaw_rate",
    ImuSample: "yaw_rate",
    DvlVelocity: "velocity",
    LaserScan: "laser",
    PointCloud: "laser",
}
_ROLE_KINDS: dict[str, frozenset[str]] = {
    "gps": frozenset({"gps"}),
    "heading": frozenset({"heading"}),
    "yaw_rate": frozenset({"yaw_rate"}),
    "velocity": frozenset({"velocity"}),
    "laser": frozenset({"laser"}),
    "autopilot": frozenset({"gps", "heading"}),
}


@dataclass(frozen=True, slots=True)
class Applied:
    """What one message did to the estimate."""

    sensor: str
    kind: str  # "gps", "heading", "velocity", "yaw_rate", "laser", "anchor", "ignored"
    absolute: bool  # an update that corrects the state (publish right away)
    accepted: int = 0
    rejected: int = 0
    initialized: int = 0
    nis: float = float("nan")
    reason: str = ""


def slice_cloud(cloud: PointCloud) -> LaserScan:
    """A lidar turn's horizontal slice (``core.horizontal_slice``) as a planar scan: uniform
    bins from -pi, float32 ranges with NaN where a bin has no return. What the estimator
    takes features from, and what the daemon records as the lidar's LaserScan view."""
    pts = np.column_stack([cloud.x_m, cloud.y_m, cloud.z_m]).astype(np.float64)
    ranges, angles = core.horizontal_slice(pts)
    r32 = ranges.astype(np.float32)
    r32[~np.isfinite(ranges)] = np.nan
    return LaserScan(
        host_mono_ns=cloud.host_mono_ns,
        host_utc_ns=cloud.host_utc_ns,
        device_ns=cloud.device_ns,
        sensor=cloud.sensor,
        ranges_m=r32,
        angle_start_rad=float(angles[0]),
        angle_increment_rad=2.0 * math.pi / angles.shape[0],  # the slice's own bin width
        source=cloud.source,
    )


def _floored(cov: FloatArray, floor: tuple[float, float]) -> FloatArray:
    """Range-bearing covariances ``(..., 2, 2)`` with their diagonal raised to at least
    ``floor`` (a copy; the inputs are symmetric)."""
    out = cov.copy()
    out[..., 0, 0] = np.maximum(out[..., 0, 0], floor[0])
    out[..., 1, 1] = np.maximum(out[..., 1, 1], floor[1])
    return out


def _rot(psi: float) -> FloatArray:
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s], [s, c]])


@dataclass(slots=True)
class _Counters:
    by_kind: dict[str, dict[str, int]] = field(default_factory=dict)

    def add(self, kind: str, outcome: str, n: int = 1) -> None:
        d = self.by_kind.setdefault(kind, {})
        d[outcome] = d.get(outcome, 0) + n


class VehicleEstimator:
    """See the module docstring. Deterministic: same calls, same floats."""

    def __init__(self, cfg: BoatConfig) -> None:
        self.cfg = cfg
        self.sensors: dict[str, SensorConfig] = dict(cfg.sensors)
        gps_mounts = [s.mount for s in cfg.sensors.values() if s.role == "gps" and s.use]
        options = cfg.estimator
        if gps_mounts:
            options = type(options)(
                **{
                    **{f: getattr(options, f) for f in options.__dataclass_fields__},
                    "gps_antenna_x_m": gps_mounts[0].x_m,
                    "gps_antenna_y_m": gps_mounts[0].y_m,
                }
            )
        self._options = options
        self._uses_gps = bool(gps_mounts)
        # Without a configured initial yaw the first sub-map waits for a heading, from any
        # sensor that gives one (a gyrocompass, a dual-antenna GNSS's HDT, the autopilot).
        self._uses_heading = cfg.frame.initial_yaw_deg is None
        self.ltp: LocalTangentPlane | None = None
        if cfg.frame.origin == "configured":
            self.ltp = LocalTangentPlane(cfg.frame.origin_lat_deg, cfg.frame.origin_lon_deg)
        self.ekf: core.EkfSlam | None = None
        self.origin: FloatArray = np.zeros(3)
        self.origin_cov: FloatArray = np.zeros((3, 3))
        self.submap_sequence = 0
        self.submap_opened_ns = 0
        self._distance_m = 0.0
        self._last_xy: FloatArray | None = None
        self._pending_fix: tuple[FloatArray, FloatArray, int, str] | None = None  # enu, cov, t
        self._pending_yaw: tuple[float, float] | None = None  # yaw, variance
        self._pending_yaw_from: tuple[str, int] | None = None  # sensor, t (None: configured)
        # Kinds of message each sensor may feed the filter (its role's).
        self._kinds: dict[str, frozenset[str]] = {
            name: _ROLE_KINDS[s.role] | ({"heading"} if s.use_heading else set())
            for name, s in cfg.sensors.items()
        }
        self._first_ns: int | None = None  # the first message's time (use_for_s counts from it)
        # (sensor, "gps" | "heading") -> time of the last update the filter used.
        self._last_used_ns: dict[tuple[str, str], int] = {}
        if cfg.frame.initial_yaw_deg is not None:
            self._pending_yaw = (
                math.radians(cfg.frame.initial_yaw_deg),
                math.radians(cfg.frame.initial_yaw_std_deg) ** 2,
            )
        self._last_velocity: tuple[int, float, float, bool] | None = None
        self._last_yaw_rate: tuple[int, float, bool] | None = None
        self._last_gps_epoch: dict[str, int] = {}
        self.velocity_body_mps = (0.0, 0.0)
        self.yaw_rate_radps = 0.0
        self.counters = _Counters()
        # Each sensor's mount as (x_m, y_m, yaw_rad): the laser features' body transform.
        self._mounts: dict[str, FloatArray] = {
            name: np.array([s.mount.x_m, s.mount.y_m, math.radians(s.mount.yaw_deg)])
            for name, s in cfg.sensors.items()
        }

    # --- state out -------------------------------------------------------------------------

    @property
    def anchored(self) -> bool:
        return self.ekf is not None

    @property
    def time_ns(self) -> int | None:
        return None if self.ekf is None else self.ekf.time_ns

    def global_pose(self) -> tuple[FloatArray, FloatArray]:
        """Vehicle pose in ENU ``o (+) x`` and its covariance."""
        if self.ekf is None:
            raise ValueError("estimator is not anchored yet")
        return core.compose_covariance(
            self.origin, self.origin_cov, self.ekf.pose, self.ekf.pose_covariance
        )

    def global_features(self) -> list[tuple[int, FloatArray, FloatArray]]:
        """(id, ENU position, 2x2 covariance) of every feature of the current sub-map."""
        if self.ekf is None:
            return []
        out = []
        for fid, m, c in zip(
            self.ekf.feature_ids,
            self.ekf.feature_positions,
            self.ekf.feature_covariances,
            strict=True,
        ):
            p, J_o, J_m = core.transform_point_jacobians(self.origin, m)
            cov = J_o @ self.origin_cov @ J_o.T + J_m @ c @ J_m.T
            out.append((int(fid), p, cov))
        return out

    # --- messages in -----------------------------------------------------------------------

    def apply(self, sensor: str, t_ns: int, msg: Message) -> Applied:
        """Use one message (at measurement time ``t_ns``) and say what it did."""
        applied = self._apply(sensor, t_ns, msg)
        if self.ekf is not None and self._last_xy is not None and applied.kind != "yaw_rate":
            # Distance travelled in the sub-map, sampled at every message but the
            # high-rate yaw-rate inputs (so that it does not depend on when the policy is
            # checked, and costs nothing at 1 kHz).
            x = self.ekf.pose
            self._distance_m += float(np.hypot(x[0] - self._last_xy[0], x[1] - self._last_xy[1]))
            self._last_xy = x[:2].copy()
        return applied

    def _apply(self, sensor: str, t_ns: int, msg: Message) -> Applied:
        scfg = self.sensors[sensor]
        if self._first_ns is None:
            self._first_ns = t_ns
        if not scfg.use:
            return Applied(sensor, "ignored", False, reason="recorded only (use = false)")
        kind = _KIND_OF.get(type(msg))
        if kind is None:
            return self._ignored(sensor, type(msg).__name__, "not used by the estimator")
        if kind not in self._kinds[sensor]:
            # Counted under the sensor's role: "heading: ignored_yaw_rate" is a gyrocompass's
            # ROT, which must not replace (or add to) the FOG's rate.
            self.counters.add(scfg.role, f"ignored_{kind}")
            return Applied(
                sensor,
                "ignored",
                False,
                reason=f"{type(msg).__name__} is not used from a {scfg.role} sensor",
            )
        if scfg.use_for_s > 0 and t_ns - self._first_ns >= scfg.use_for_s * 1e9:
            self.counters.add(kind, "withheld")
            return Applied(sensor, "ignored", False, reason="withheld (past use_for_s)")
        if isinstance(msg, GpsFix):
            return self._gps(sensor, scfg, t_ns, msg)
        if isinstance(msg, Heading):
            if msg.heading_rad is None or not msg.valid or msg.yaw_enu_rad is None:
                return self._ignored(sensor, "heading", "invalid heading")
            if msg.reference is HeadingReference.MAGNETIC:
                return self._ignored(sensor, "heading", "magnetic heading (declination unknown)")
            std = (
                msg.std_rad
                if msg.std_rad is not None
                else math.radians(scfg.std or _DEFAULT_HEADING_STD_DEG)
            )
            yaw = msg.yaw_enu_rad - math.radians(scfg.mount.yaw_deg)
            return self._heading(sensor, scfg, t_ns, yaw, std * std)
        if isinstance(msg, Attitude):
            if msg.yaw_rad is None:
                return self._ignored(sensor, "heading", "no yaw")
            std = (
                msg.yaw_std_rad
                if msg.yaw_std_rad is not None
                else math.radians(scfg.std or _DEFAULT_HEADING_STD_DEG)
            )
            return self._heading(sensor, scfg, t_ns, math.pi / 2 - msg.yaw_rad, std * std)
        if isinstance(msg, YawRate):
            if msg.yaw_rate_radps is None:
                return self._ignored(sensor, "yaw_rate", "empty")
            return self._yaw_rate(sensor, scfg, t_ns, msg.yaw_rate_radps, msg.valid)
        if isinstance(msg, ImuSample):
            return self._imu(sensor, scfg, t_ns, msg)
        if isinstance(msg, DvlVelocity):
            return self._dvl(sensor, scfg, t_ns, msg)
        if isinstance(msg, LaserScan):
            ranges = np.asarray(msg.ranges_m, dtype=np.float64)
            return self._laser(sensor, scfg, t_ns, ranges, msg.angles_rad)
        if isinstance(msg, PointCloud):
            # The daemon slices each turn once, before the reorder buffer (it records the
            # slice too); a cloud given here directly is sliced the same way.
            scan = slice_cloud(msg)
            ranges = np.asarray(scan.ranges_m, dtype=np.float64)
            return self._laser(sensor, scfg, t_ns, ranges, scan.angles_rad)
        return self._ignored(sensor, type(msg).__name__, "not used by the estimator")

    def _ignored(self, sensor: str, kind: str, reason: str) -> Applied:
        self.counters.add(kind, "ignored")
        return Applied(sensor, "ignored", False, reason=reason)

    # --- absolute updates: decimation and correlated errors --------------------------------

    def _decimated(self, sensor: str, scfg: SensorConfig, kind: str, t_ns: int) -> bool:
        """True (and counted) when ``min_interval_s`` has not passed since the last update of
        this kind from this sensor that the filter used."""
        if scfg.min_interval_s <= 0:
            return False
        last = self._last_used_ns.get((sensor, kind))
        if last is None or t_ns - last >= scfg.min_interval_s * (1.0 - _INTERVAL_SLACK) * 1e9:
            return False
        self.counters.add(kind, "decimated")
        return True

    def absolute_variance_factor(self, sensor: str, kind: str, t_ns: int) -> float:
        """``max(1, correlation_time_s / dt_used)``: by how much ``correlated_std^2`` is
        multiplied in the variance of an update of ``kind`` ("gps" or "heading") from
        ``sensor`` at ``t_ns``.

        The sensor's error is white (``std``, or what the message says) plus a slow bias of
        std ``correlated_std`` with a first-order Gauss-Markov time constant
        ``correlation_time_s`` (tau). Successive updates share the bias, and a filter that
        treats them as independent averages it away: N updates within tau would shrink its
        variance N-fold while the bias stays as it was. Within tau, N updates carry about the
        information of one measurement of the bias, not N times it. Giving each the variance
        ``std^2 + correlated_std^2 * tau / dt_used`` (dt_used the spacing of used updates)
        makes the tau / dt_used updates of one correlation time together worth about one
        ``correlated_std^2``, and the white part still averages down. ``dt_used =
        max(min_interval_s, time since the last used update)`` (the first update: the
        configured ``rate_hz`` or ``min_interval_s``; without either its factor is 1, exact
        for a lone measurement). After a gap longer than tau the factor is 1: the bias has
        decorrelated. This is a bound, not a model: over spans much longer than tau the
        averaged bias's variance tends to ``correlated_std^2 * 2 tau / span``, so a long
        stretch of updates is up to 2x overconfident in that part; over spans up to ~2 tau
        it is conservative. Estimating the bias as a state would be exact but the local
        filter's state is the sub-map's (CLSF) and a bias state would not carry across
        sub-maps.
        """
        scfg = self.sensors[sensor]
        last = self._last_used_ns.get((sensor, kind))
        if last is not None:
            spacing_s = (t_ns - last) * 1e-9
        else:
            spacing_s = 1.0 / scfg.rate_hz if scfg.rate_hz > 0 else 0.0
        dt_used = max(scfg.min_interval_s, spacing_s)
        if dt_used <= 0.0:
            return 1.0
        return max(1.0, scfg.correlation_time_s / dt_used)

    # --- anchoring -------------------------------------------------------------------------

    def _try_anchor(self, t_ns: int) -> bool:
        if self.ekf is not None:
            return True
        yaw = self._pending_yaw
        if self._uses_gps:
            if self._pending_fix is None or yaw is None:
                return False
            enu, cov, fix_ns, fix_sensor = self._pending_fix
            psi, var_psi = yaw
            # The first sub-map is the tangent plane itself, known exactly; the filter starts
            # at the vehicle reference point, the lever arm a behind the antenna:
            # p = z - R(psi) a, so dp/dpsi = -R'(psi) a and the heading's variance reaches the
            # position through it (first order).
            ax, ay = self._options.gps_antenna_x_m, self._options.gps_antenna_y_m
            c, s = math.cos(psi), math.sin(psi)
            J = np.array([s * ax + c * ay, -c * ax + s * ay])
            pose = np.array([enu[0] - (c * ax - s * ay), enu[1] - (s * ax + c * ay), psi])
            P = np.zeros((3, 3))
            P[:2, :2] = cov + var_psi * np.outer(J, J)
            P[:2, 2] = P[2, :2] = var_psi * J
            P[2, 2] = var_psi
            self.origin = np.zeros(3)
            self.origin_cov = np.zeros((3, 3))
            self.ekf = core.EkfSlam(self._options, pose, 0.5 * (P + P.T), time_ns=t_ns)
            self._last_used_ns[(fix_sensor, "gps")] = fix_ns
        else:
            if self._uses_heading and yaw is None:
                return False
            self.origin = np.array([0.0, 0.0, yaw[0] if yaw else 0.0])
            self.origin_cov = np.zeros((3, 3))
            self.ekf = core.EkfSlam(self._options, time_ns=t_ns)
        if self._pending_yaw_from is not None:
            yaw_sensor, yaw_ns = self._pending_yaw_from
            self._last_used_ns[(yaw_sensor, "heading")] = yaw_ns
        self.submap_opened_ns = t_ns
        self._last_xy = self.ekf.pose[:2].copy()
        # Inputs seen before the anchor hold from now on.
        if self._last_velocity is not None:
            _, u, v, valid = self._last_velocity
            self.ekf.set_velocity(t_ns, u, v, valid)
        if self._last_yaw_rate is not None:
            _, r, valid = self._last_yaw_rate
            self.ekf.set_yaw_rate(t_ns, r, valid)
        self.counters.add("anchor", "opened")
        return True

    # --- measurements ----------------------------------------------------------------------

    def _gps(self, sensor: str, scfg: SensorConfig, t_ns: int, fix: GpsFix) -> Applied:
        if not fix.valid or fix.lat_deg is None or fix.lon_deg is None:
            return self._ignored(sensor, "gps", "no valid fix")
        if fix.quality is not None:
            rank = _QUALITY_RANK.get(fix.quality, 0)
            if rank < _MIN_RANK.get(scfg.min_fix_quality, 1):
                return self._ignored(sensor, "gps", f"fix quality {fix.quality.name}")
        # One update per receiver epoch: GGA, RMC, GNS of the same epoch are one measurement,
        # and a duplicated sentence is not new information.
        if fix.time_of_day_ns is not None:
            last = self._last_gps_epoch.get(sensor)
            if last == fix.time_of_day_ns:
                return self._ignored(sensor, "gps", "epoch already used")
            # An older epoch arriving late (out of order) is stale: the filter is past it.
            # Day wrap: an epoch 12 h "older" is the next day.
            if last is not None and 0 < last - fix.time_of_day_ns < 43_200 * 10**9:
                return self._ignored(sensor, "gps", "older epoch (out of order)")
            self._last_gps_epoch[sensor] = fix.time_of_day_ns
        if self.ltp is None:
            self.ltp = LocalTangentPlane(fix.lat_deg, fix.lon_deg, 0.0)
        e, n, _ = self.ltp.to_enu(fix.lat_deg, fix.lon_deg, 0.0)
        if fix.std_east_m is not None and fix.std_north_m is not None:
            cov = np.diag([fix.std_east_m**2, fix.std_north_m**2])
        elif fix.hdop is not None:
            cov = np.eye(2) * (fix.hdop * scfg.uere_m) ** 2
        else:
            cov = np.eye(2) * (scfg.std or _DEFAULT_GPS_STD_M) ** 2
        if self.ekf is not None and self._decimated(sensor, scfg, "gps", t_ns):
            return Applied(sensor, "ignored", False, reason="decimated (min_interval_s)")
        if scfg.correlated_std > 0:
            factor = self.absolute_variance_factor(sensor, "gps", t_ns)
            cov = cov + np.eye(2) * (scfg.correlated_std**2 * factor)
        z = np.array([e, n])
        if self.ekf is None:
            self._pending_fix = (z, cov, t_ns, sensor)
            if self._try_anchor(t_ns):
                return Applied(sensor, "anchor", True, reason="first sub-map opened at fix")
            return Applied(sensor, "anchor", False, reason="waiting for heading")
        self.ekf.advance_to(t_ns)
        # z_local = R(psi_o)^T (z - t_o), with the origin's uncertainty added to first order.
        R = _rot(self.origin[2])
        d = z - self.origin[:2]
        z_local = R.T @ d
        J_t = -R.T
        c, s = math.cos(self.origin[2]), math.sin(self.origin[2])
        J_psi = np.array([[-s, c], [-c, -s]]) @ d
        J_o = np.column_stack([J_t, J_psi])
        cov_local = R.T @ cov @ R + J_o @ self.origin_cov @ J_o.T
        r = self.ekf.update_gps(z_local, 0.5 * (cov_local + cov_local.T))
        self.counters.add("gps", r.reason)
        if r.accepted:
            self._last_used_ns[(sensor, "gps")] = t_ns
        return Applied(
            sensor,
            "gps",
            True,
            accepted=int(r.accepted),
            rejected=int(not r.accepted),
            nis=r.nis,
            reason=r.reason,
        )

    def _heading(
        self, sensor: str, scfg: SensorConfig, t_ns: int, yaw_enu: float, var: float
    ) -> Applied:
        if self.ekf is not None and self._decimated(sensor, scfg, "heading", t_ns):
            return Applied(sensor, "ignored", False, reason="decimated (min_interval_s)")
        # correlated_std is in the role's unit: degrees for a heading sensor (a GPS's
        # use_heading is not inflated: its correlated_std is metres of position).
        if scfg.correlated_std > 0 and scfg.role != "gps":
            factor = self.absolute_variance_factor(sensor, "heading", t_ns)
            var += math.radians(scfg.correlated_std) ** 2 * factor
        if self.ekf is None:
            self._pending_yaw = (yaw_enu, var)
            self._pending_yaw_from = (sensor, t_ns)
            if self._try_anchor(t_ns):
                return Applied(sensor, "anchor", True, reason="first sub-map opened at heading")
            return Applied(sensor, "anchor", False, reason="waiting for a GPS fix")
        self.ekf.advance_to(t_ns)
        local = math.remainder(yaw_enu - self.origin[2], 2.0 * math.pi)
        r = self.ekf.update_heading(local, var + self.origin_cov[2, 2])
        self.counters.add("heading", r.reason)
        if r.accepted:
            self._last_used_ns[(sensor, "heading")] = t_ns
        return Applied(
            sensor,
            "heading",
            True,
            accepted=int(r.accepted),
            rejected=int(not r.accepted),
            nis=r.nis,
            reason=r.reason,
        )

    def _yaw_rate(
        self, sensor: str, scfg: SensorConfig, t_ns: int, rate: float, valid: bool
    ) -> Applied:
        if scfg.remove_earth_rate:
            # An upright gyro senses the local vertical component of Earth's rotation,
            # counter-clockwise seen from above in the northern hemisphere.
            if self.ltp is None:
                self.counters.add("yaw_rate", "earth_rate_unknown")
            else:
                rate -= EARTH_RATE_RADPS * math.sin(math.radians(self.ltp.lat_deg))
        self._last_yaw_rate = (t_ns, rate, valid)
        if valid:
            self.yaw_rate_radps = rate
        if self.ekf is not None:
            self.ekf.advance_to(t_ns)
            self.ekf.set_yaw_rate(t_ns, rate, valid)
        self.counters.add("yaw_rate", "input" if valid else "invalid")
        return Applied(sensor, "yaw_rate", False)

    def _imu(self, sensor: str, scfg: SensorConfig, t_ns: int, msg: ImuSample) -> Applied:
        valid = bool(msg.gyro_valid[2])
        if msg.angular_rate_radps is not None:
            return self._yaw_rate(sensor, scfg, t_ns, msg.angular_rate_radps[2], valid)
        if msg.delta_angle_rad is not None:
            if not scfg.rate_hz > 0:
                return self._ignored(sensor, "yaw_rate", "delta angles need rate_hz")
            dt = (1 + msg.missed_before) / scfg.rate_hz
            return self._yaw_rate(sensor, scfg, t_ns, msg.delta_angle_rad[2] / dt, valid)
        return self._ignored(sensor, "yaw_rate", "no gyro data")

    def _dvl(self, sensor: str, scfg: SensorConfig, t_ns: int, msg: DvlVelocity) -> Applied:
        if not msg.valid or msg.velocity_mps is None:
            u = v = 0.0
            valid = False
        else:
            vx, vy, _ = msg.velocity_mps
            if msg.frame in (DvlFrame.INSTRUMENT, DvlFrame.FRD):
                # x forward (or beam 1 -> 2), y starboard (z down for a down-looking head):
                # FLU is (x, -y), then the mounting rotation.
                b = _rot(math.radians(scfg.mount.yaw_deg)) @ np.array([vx, -vy])
            elif msg.frame is DvlFrame.SHIP:
                b = np.array([vy, -vx])  # (starboard, forward) -> (forward, port)
            elif msg.frame is DvlFrame.EARTH and self.ekf is not None:
                psi = self.origin[2] + self.ekf.pose[2]
                b = _rot(psi).T @ np.array([vx, vy])
            else:
                return self._ignored(sensor, "velocity", f"frame {msg.frame.value} not usable")
            # Lever arm: v_ref = v_sensor - omega x r.
            r = self.yaw_rate_radps
            u = float(b[0] + r * scfg.mount.y_m)
            v = float(b[1] - r * scfg.mount.x_m)
            valid = True
        self._last_velocity = (t_ns, u, v, valid)
        if valid:
            self.velocity_body_mps = (u, v)
        if self.ekf is not None:
            self.ekf.advance_to(t_ns)
            self.ekf.set_velocity(t_ns, u, v, valid)
        self.counters.add("velocity", "input" if valid else "dropout")
        return Applied(sensor, "velocity", False, reason="" if valid else "dropout")

    def _laser(
        self,
        sensor: str,
        scfg: SensorConfig,
        t_ns: int,
        ranges: FloatArray,
        angles: FloatArray,
    ) -> Applied:
        z_all, cov_all = core.laser_observations(
            ranges, angles, self._mounts[sensor], self.cfg.laser_features
        )
        n = z_all.shape[0]
        if self.ekf is None or n == 0:
            self.counters.add("laser", "no_features" if n == 0 else "not_anchored")
            return Applied(sensor, "laser", False, reason=f"{n} features")
        self.ekf.advance_to(t_ns)
        # The extractor's covariance is the range noise propagated through the fit; the
        # filter's range_sigma_m / bearing_sigma_rad are the floor of its diagonal (model
        # errors the propagation lacks: the circle model, corners of rounded edges, the
        # scan's motion). Raising diagonal entries keeps the matrix positive definite.
        floor = (self._options.range_sigma_m**2, self._options.bearing_sigma_rad**2)
        # One call per scan, each feature with its own covariance, in every association mode:
        # the scan is associated as a whole (JCBB jointly, nearest neighbour one feature per
        # observation) and its misses are counted once.
        results = self.ekf.update_range_bearing(z_all, covariance=_floored(cov_all, floor))
        acc = sum(1 for r in results if r.accepted and r.reason == "accepted")
        ini = sum(1 for r in results if r.reason == "initialized")
        rej = len(results) - acc - ini
        for r in results:
            self.counters.add("laser", r.reason)
        return Applied(sensor, "laser", True, accepted=acc, rejected=rej, initialized=ini)

    # --- sub-map policy --------------------------------------------------------------------

    def maybe_close_submap(self, t_ns: int) -> ClosedSubmap | None:
        """Close the sub-map if the policy says so (no effect otherwise)."""
        if self.ekf is None:
            return None
        p = self.cfg.submap
        reason = ""
        if p.max_duration_s > 0 and t_ns - self.submap_opened_ns >= p.max_duration_s * 1e9:
            reason = "duration"
        elif p.max_distance_m > 0 and self._distance_m >= p.max_distance_m:
            reason = "distance"
        elif p.max_features > 0 and self.ekf.num_features >= p.max_features:
            reason = "features"
        if not reason:
            return None
        return self.close_submap(t_ns, reason)

    def close_submap(self, t_ns: int, reason: str) -> ClosedSubmap:
        if self.ekf is None:
            raise ValueError("estimator is not anchored yet")
        self.ekf.advance_to(t_ns)
        closed = ClosedSubmap(
            vehicle_id=self.cfg.vehicle_id,
            sequence=self.submap_sequence,
            opened_ns=self.submap_opened_ns,
            closed_ns=t_ns,
            origin=(float(self.origin[0]), float(self.origin[1]), float(self.origin[2])),
            origin_covariance=tuple(float(v) for v in self.origin_cov.reshape(-1)),
            state=tuple(float(v) for v in self.ekf.state),
            covariance=tuple(float(v) for v in self.ekf.covariance.reshape(-1)),
            feature_ids=tuple(int(i) for i in self.ekf.feature_ids),
            reason=reason,
            feature_confirmed=tuple(bool(c) for c in self.ekf.feature_confirmed),
            vehicle_state_dim=int(self.ekf.vehicle_state_dim),
        )
        # The new sub-map starts at the vehicle's global pose, which carries the old origin's
        # uncertainty and the sub-map's pose uncertainty (CLSF: a state augmentation).
        pose, cov = self.global_pose()
        self.origin, self.origin_cov = pose, cov
        self.ekf.reset_submap()
        self.submap_sequence += 1
        self.submap_opened_ns = t_ns
        self._distance_m = 0.0
        self._last_xy = np.zeros(2)
        self.counters.add("submap", reason)
        return closed

    def set_origin(self, origin: FloatArray, covariance: FloatArray) -> None:
        """Replace the current sub-map's origin (ENU) and its covariance, e.g. by the fusion
        node's estimate after a CLSF fusion; the local filter is untouched."""
        if covariance.shape != (3, 3) or origin.shape != (3,):
            raise ValueError("origin must be (3,) and covariance (3, 3)")
        self.origin = np.array(origin, dtype=np.float64)
        self.origin_cov = 0.5 * (covariance + covariance.T)
        self.counters.add("submap", "origin_from_link")
