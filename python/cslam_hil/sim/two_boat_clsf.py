"""The seed paper's CLSF experiment in simulation: two boats, identical noise, overlapping loops.

Two boats drive overlapping circuits among point features, each measuring body velocity
(DVL-like), yaw rate (FOG-like) and range-bearing to features within range, with known
feature labels. Each boat runs EKF-SLAM (:class:`cslam_hil.core.ekf.EkfSlam`) in its own
sub-map; every ``fuse_every_s`` both sub-maps are fused into the global map
(:class:`cslam_hil.core.clsf.Clsf`) and the local filters restart at the fused poses.
For comparison, boat 1's measurements also feed a single-vehicle EKF-SLAM in the global frame.

The run records each boat's global pose estimate and covariance under CLSF (``o_i (+)
x_v``), boat 1's single-vehicle estimate, the truth, and the position covariance just before
and after each fusion: what the saw-tooth, error and NEES checks and the figures need.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from cslam_hil.core.clsf import (
    AlignmentOptions,
    AlignmentResult,
    Clsf,
    FusionOptions,
    LocalMap,
    align_constellations,
)
from cslam_hil.core.ekf import EkfSlam, EkfSlamOptions
from cslam_hil.core.se2 import wrap_angle

__all__ = ["FusionEvent", "TwoBoatOptions", "TwoBoatRun", "nees", "run_two_boats"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class TwoBoatOptions:
    """The experiment; defaults are a harbour-sized scene at walking-pace boat speed."""

    duration_s: float = 300.0
    """Length of the run."""
    dt_s: float = 0.1
    """Prediction step and odometry rate (10 Hz)."""
    scan_period_s: float = 1.0
    """Range-bearing scans at 1 Hz."""
    fuse_every_s: float = 50.0
    """Both sub-maps are fused this often (the seed paper fuses periodically)."""
    speed_mps: float = 1.5
    """Surge speed of both boats."""
    loop_radius_m: float = 40.0
    """Each boat drives a circle of this radius; the circles overlap."""
    loop_separation_m: float = 50.0
    """Distance between the two circles' centres."""
    n_features: int = 40
    """Point features scattered over the area both loops cover."""
    max_range_m: float = 30.0
    """Features closer than this are measured."""
    range_sigma_m: float = 0.3
    bearing_sigma_rad: float = 0.02
    velocity_noise_density: float = 0.05
    """m/s/sqrt(Hz), surge and sway alike (identical noise on both boats)."""
    yaw_rate_noise_density: float = 0.003
    """rad/s/sqrt(Hz)."""
    start_sigma_m: float = 0.5
    """Start pose uncertainty (a GPS fix before leaving the quay)."""
    start_sigma_rad: float = 0.02
    unknown_start: bool = False
    """Boat 2's start is unknown: its first sub-map is aligned to the global map by feature
    constellations before it is fused (and it is not fused until the alignment is accepted)."""
    run_single_vehicle: bool = True
    """Also run boat 1 alone (single-vehicle EKF-SLAM on the same measurements)."""
    seed: int = 0


@dataclass(frozen=True, slots=True)
class FusionEvent:
    t_s: float
    vehicles: list[int]
    duplicates: int
    features_added: int
    position_norm_before_m2: dict[int, float]
    position_norm_after_m2: dict[int, float]


@dataclass(slots=True)
class TwoBoatRun:
    t_s: FloatArray
    truth: dict[int, FloatArray]  # (T, 3) per boat
    clsf_pose: dict[int, FloatArray]  # (T, 3)
    clsf_cov: dict[int, FloatArray]  # (T, 3, 3)
    single_pose: FloatArray  # boat 1 alone, (T, 3); empty when not run
    single_cov: FloatArray
    fusions: list[FusionEvent]
    features_truth: FloatArray
    global_features: FloatArray
    global_feature_ids: npt.NDArray[np.int64]
    alignment_inliers: int = 0
    aligned_at_s: float = math.nan
    alignment_error_m: float = math.nan
    extra: dict[str, float] = field(default_factory=dict)


def position_norm(cov: FloatArray) -> FloatArray:
    """Spectral norm (largest eigenvalue) of the 2x2 position block(s), m^2."""
    c = np.asarray(cov)[..., :2, :2]
    return np.asarray(np.linalg.eigvalsh(c)[..., -1], dtype=np.float64)


def nees(truth: FloatArray, est: FloatArray, cov: FloatArray) -> FloatArray:
    """Normalized estimation error squared of (x, y, psi) rows, heading error wrapped."""
    e = np.asarray(est) - np.asarray(truth)
    e[..., 2] = wrap_angle(e[..., 2])
    sol = np.linalg.solve(cov, e[..., None])[..., 0]
    return np.asarray(np.einsum("...i,...i->...", e, sol), dtype=np.float64)


def _features(rng: np.random.Generator, opts: TwoBoatOptions) -> FloatArray:
    """Features spread over the band both circles sweep, kept >= 4 m apart."""
    r, s = opts.loop_radius_m, opts.loop_separation_m
    lo = np.array([-r - 15.0, -r - 15.0])
    hi = np.array([s + r + 15.0, r + 15.0])
    pts: list[FloatArray] = []
    while len(pts) < opts.n_features:
        p = rng.uniform(lo, hi)
        if all(np.linalg.norm(p - q) > 4.0 for q in pts):
            pts.append(p)
    return np.asarray(pts)


def _ekf_options(opts: TwoBoatOptions) -> EkfSlamOptions:
    return EkfSlamOptions(
        velocity_u_noise_density=opts.velocity_noise_density,
        velocity_v_noise_density=opts.velocity_noise_density,
        yaw_rate_noise_density=opts.yaw_rate_noise_density,
        range_sigma_m=opts.range_sigma_m,
        bearing_sigma_rad=opts.bearing_sigma_rad,
        association="known",
        # Known labels: the gate only guards against gross errors, which this sim has none of;
        # a tight gate would censor the tails and bias the NEES test.
        individual_gate_probability=0.999999,
        new_feature_gate_probability=0.999999,
        max_range_m=opts.max_range_m,
    )


def _local_map(vehicle: int, ekf: EkfSlam) -> LocalMap:
    return LocalMap.from_filter_state(
        vehicle, ekf.state, ekf.covariance, ekf.feature_ids, ekf.vehicle_state_dim
    )


def _pose_only(vehicle: int, ekf: EkfSlam) -> LocalMap:
    return LocalMap.create(vehicle, ekf.pose, [], np.zeros((0, 2)), ekf.pose_covariance)


def run_two_boats(opts: TwoBoatOptions | None = None) -> TwoBoatRun:
    """One Monte Carlo run of the experiment (deterministic for a given ``seed``)."""
    o = opts or TwoBoatOptions()
    rng = np.random.default_rng(o.seed)
    feats = _features(rng, o)
    r = o.loop_radius_m
    # Boat 1 circles (0, 0) counter-clockwise; boat 2 circles (s, 0) clockwise: the circles
    # cross, so both boats see the features in the lens between them.
    starts = {
        1: np.array([0.0, -r, 0.0]),
        2: np.array([o.loop_separation_m, -r, math.pi]),
    }
    yaw_rates = {1: o.speed_mps / r, 2: -o.speed_mps / r}
    p0 = np.diag([o.start_sigma_m**2, o.start_sigma_m**2, o.start_sigma_rad**2])
    start_est = {v: starts[v] + rng.multivariate_normal(np.zeros(3), p0) for v in starts}
    ekf_opts = _ekf_options(o)
    clsf = Clsf(FusionOptions(association="known_ids"))
    local = {v: EkfSlam(ekf_opts) for v in starts}
    registered = {1: True, 2: not o.unknown_start}
    clsf.add_vehicle(1, start_est[1], p0)
    if registered[2]:
        clsf.add_vehicle(2, start_est[2], p0)
    single = (
        EkfSlam(ekf_opts, pose=start_est[1], pose_covariance=p0) if o.run_single_vehicle else None
    )

    truth = {v: starts[v].copy() for v in starts}
    n_steps = round(o.duration_s / o.dt_s)
    scan_every = round(o.scan_period_s / o.dt_s)
    fuse_every = round(o.fuse_every_s / o.dt_s)
    sd_v = o.velocity_noise_density / math.sqrt(o.dt_s)
    sd_r = o.yaw_rate_noise_density / math.sqrt(o.dt_s)
    rb_cov = np.diag([o.range_sigma_m**2, o.bearing_sigma_rad**2])

    t_rec: list[float] = []
    rec_truth: dict[int, list[FloatArray]] = {1: [], 2: []}
    rec_pose: dict[int, list[FloatArray]] = {1: [], 2: []}
    rec_cov: dict[int, list[FloatArray]] = {1: [], 2: []}
    rec_single: list[FloatArray] = []
    rec_single_cov: list[FloatArray] = []
    fusions: list[FusionEvent] = []
    run = TwoBoatRun(
        t_s=np.zeros(0),
        truth={},
        clsf_pose={},
        clsf_cov={},
        single_pose=np.zeros((0, 3)),
        single_cov=np.zeros((0, 3, 3)),
        fusions=fusions,
        features_truth=feats,
        global_features=np.zeros((0, 2)),
        global_feature_ids=np.zeros(0, dtype=np.int64),
    )
    for step in range(1, n_steps + 1):
        t = step * o.dt_s
        for v in starts:
            # Truth moves with the commanded inputs (plus a slow yaw-rate wiggle so the loops
            # are not perfect circles); the boat measures them with white noise.
            r_true = yaw_rates[v] * (1.0 + 0.3 * math.sin(0.05 * t + v))
            x, y, psi = truth[v]
            # Exact arc for constant speed and yaw rate over the step (chord along mid-heading).
            dpsi = r_true * o.dt_s
            chord = o.speed_mps * o.dt_s * (math.sin(dpsi / 2) / (dpsi / 2) if dpsi else 1.0)
            mid = psi + dpsi / 2
            truth[v] = np.array(
                [
                    x + chord * math.cos(mid),
                    y + chord * math.sin(mid),
                    float(wrap_angle(psi + dpsi)),
                ]
            )
            u_meas = o.speed_mps + sd_v * rng.standard_normal()
            v_meas = sd_v * rng.standard_normal()
            r_meas = r_true + sd_r * rng.standard_normal()
            local[v].predict(o.dt_s, (u_meas, v_meas), r_meas)
            if v == 1 and single is not None:
                single.predict(o.dt_s, (u_meas, v_meas), r_meas)
        if step % scan_every == 0:
            for v in starts:
                d = feats - truth[v][:2]
                rng_m = np.hypot(d[:, 0], d[:, 1])
                seen = np.flatnonzero(rng_m < o.max_range_m)
                if seen.size == 0:
                    continue
                bearing = np.arctan2(d[seen, 1], d[seen, 0]) - truth[v][2]
                z = np.column_stack(
                    [
                        rng_m[seen] + o.range_sigma_m * rng.standard_normal(seen.size),
                        wrap_angle(bearing + o.bearing_sigma_rad * rng.standard_normal(seen.size)),
                    ]
                )
                local[v].update_range_bearing(z, seen.astype(np.int64), rb_cov)
                if v == 1 and single is not None:
                    single.update_range_bearing(z, seen.astype(np.int64), rb_cov)
        if step % fuse_every == 0:
            if not registered[2]:
                res = _try_align(clsf, local[2])
                if res is not None:
                    registered[2] = True
                    run.alignment_inliers = res.inliers
                    run.aligned_at_s = t
                    run.alignment_error_m = float(
                        np.linalg.norm(res.T_global_local[:2] - starts[2][:2])
                    )
            maps = [_local_map(v, local[v]) for v in starts if registered[v]]
            before = {
                lm.vehicle_id: float(
                    position_norm(
                        clsf.vehicle_global_pose(_pose_only(lm.vehicle_id, local[lm.vehicle_id]))[1]
                    )
                )
                for lm in maps
            }
            s = clsf.fuse(maps)
            for lm in maps:
                local[lm.vehicle_id].reset_submap()
            after = {v: float(position_norm(clsf.origin(v)[1])) for v in before}
            fusions.append(
                FusionEvent(
                    t, list(s.vehicles), s.duplicates_found, s.features_added, before, after
                )
            )
        if step % scan_every == 0:
            t_rec.append(t)
            for v in starts:
                rec_truth[v].append(truth[v].copy())
                if registered[v]:
                    pose, cov = clsf.vehicle_global_pose(_pose_only(v, local[v]))
                else:
                    pose, cov = np.full(3, np.nan), np.full((3, 3), np.nan)
                rec_pose[v].append(pose)
                rec_cov[v].append(cov)
            if single is not None:
                rec_single.append(single.pose)
                rec_single_cov.append(single.pose_covariance)
    run.t_s = np.asarray(t_rec)
    run.truth = {v: np.asarray(rec_truth[v]) for v in starts}
    run.clsf_pose = {v: np.asarray(rec_pose[v]) for v in starts}
    run.clsf_cov = {v: np.asarray(rec_cov[v]) for v in starts}
    if single is not None:
        run.single_pose = np.asarray(rec_single)
        run.single_cov = np.asarray(rec_single_cov)
    run.global_features = clsf.feature_positions()
    run.global_feature_ids = clsf.feature_ids
    return run


def _try_align(clsf: Clsf, ekf2: EkfSlam) -> AlignmentResult | None:
    """Aligns boat 2's first sub-map to the global map by feature constellations (labels are
    not used for this) and registers boat 2 at the aligned pose when it is accepted."""
    if clsf.num_features == 0 or ekf2.num_features == 0:
        return None
    res = align_constellations(
        ekf2.feature_positions, clsf.feature_positions(), AlignmentOptions(inlier_distance_m=1.5)
    )
    if not res.aligned:
        return None
    # The aligned pose is only a linearization point: the origin gets a wide prior so that
    # the first fusion's constraints (not the alignment) determine it, and the neglected
    # correlation between the alignment and the global features cannot make it overconfident.
    clsf.add_vehicle(2, res.T_global_local, np.diag([25.0, 25.0, 0.25]))
    return res
