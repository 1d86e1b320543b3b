"""Mode ``clsf``: the listed robots as vehicles of one Constrained Local Sub-map Filter.

Each robot runs the C++ EKF-SLAM (same options as mode ``ekf``) in its own sub-map, started
at its ground-truth start pose; every ``fuse_every_s`` the sub-maps of all started robots
are fused (known landmark ids) into the global map (:class:`cslam_hil.core.clsf.Clsf`) and
each robot's filter restarts at its fused pose. Between fusions a robot's reported pose is
``o_i (+) x_v`` with its first-order covariance, recorded after every odometry sample (the
times mode ``ekf`` reports, so the modes are scored alike).

Default period, ``DEFAULT_FUSE_EVERY_S`` = 2 s: a robot's sub-map knows nothing of the global
map until the next fusion, so a short period hands the team's landmark estimates to each
robot sooner (fusing the 15-landmark maps costs well under a millisecond), while each new
sub-map re-initializes its landmarks from single sightings, whose errors only the fusion
gate catches. On Dataset 6 periods of 1, 2 and 3 s give team ATE 0.235, 0.232 and 0.246 m;
2 s is the best and the figures are not sensitive to it.

With ``robot_sightings`` a sighting of robot b by robot a at time t becomes a pair of local
features with one shared label: in a's sub-map, the sighted position initialized from the
range-bearing measurement; in b's, a clone of b's own position at t (state augmentation with
a copy, exact). At the next fusion the pair is a duplicate, so the constraint imposes the
measurement between the two robots; the clone features are then marginalized out of the
global map. Pairs beyond the fusion gate are refused (barcode misreads).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from cslam_hil.datasets.mrclam import MrclamDataset, RobotLog
from cslam_hil.eval.mrclam.ekf import START_SD, LostPoseRecovery, ekf_options
from cslam_hil.eval.mrclam.events import robot_events
from cslam_hil.eval.types import EvalSettings, RobotRun, UpdateLog

if TYPE_CHECKING:
    from cslam_hil.core.clsf import Clsf
    from cslam_hil.core.ekf import EkfSlam

__all__ = [
    "DEFAULT_FUSE_EVERY_S",
    "SIGHTING_LABEL_BASE",
    "GlobalMapScreen",
    "global_poses",
    "run",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

DEFAULT_FUSE_EVERY_S = 2.0
# Labels of robot-sighting features: far above the landmark subjects (6..20).
SIGHTING_LABEL_BASE = 1_000_000
# Every labelled pair (landmark or sighting) beyond this chi-square(2) quantile at fusion
# is refused and the local feature dropped: a local filter never gates the observation that
# initializes a feature, so in short sub-maps the 3 % outlier sightings would otherwise
# reach the global map. Wide (0.99999) because the filters on MRCLAM's commanded odometry
# are overconfident (NEES ~20-50): a tight gate (0.99) refuses good pairs of a drifting
# robot, which then never recovers (Dataset 6 robot 3 diverges to 2.8 m).
FUSION_GATE_PROBABILITY = 0.99999


@dataclass
class _RobotInput:
    robot: int
    t0_ns: int
    pose0: FloatArray
    t_ns: IntArray
    kind: npt.NDArray[np.int32]
    values: FloatArray
    feature_id: IntArray
    cursor: int = 0


def robot_inputs(log: RobotLog, settings: EvalSettings) -> _RobotInput:
    """One robot's odometry and landmark events from its start, as EkfSlam.run arrays."""
    from cslam_hil.core.ekf import EventKind

    ev = robot_events(log, settings)
    if ev.held_command is None:
        return _RobotInput(
            log.robot, ev.t0_ns, ev.pose0, ev.t_ns, ev.kind, ev.values, ev.feature_id
        )
    # The last command before the start holds at the start: an odometry event at t0.
    first = np.array([[ev.held_command[0], ev.held_command[1], 0, 0, 0]])
    t = np.concatenate(([ev.t0_ns], ev.t_ns))
    kind = np.concatenate(([int(EventKind.ODOMETRY)], ev.kind)).astype(np.int32)
    values = np.vstack((first, ev.values))
    feature_id = np.concatenate(([-1], ev.feature_id))
    return _RobotInput(log.robot, ev.t0_ns, ev.pose0, t, kind, values, feature_id)


def sightings(
    dataset: MrclamDataset, robots: Sequence[int]
) -> list[tuple[int, int, int, float, float]]:
    """Robot-to-robot sightings among the listed robots: (t_ns, observer, target, range,
    bearing), in time order."""
    out: list[tuple[int, int, int, float, float]] = []
    for r in robots:
        s = dataset.robots[r].robot_sightings
        for i in range(len(s)):
            target = int(s.subject[i])
            if target in robots and target != r:
                out.append(
                    (int(s.t_ns[i]), r, target, float(s.range_m[i]), float(s.bearing_rad[i]))
                )
    out.sort()
    return out


def global_poses(
    origin: FloatArray, origin_cov: FloatArray, local_pose: FloatArray, local_cov: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """``o (+) x`` for rows of local poses (N, 3), with ``J_o P_o J_o^T + J_x P_x J_x^T``."""
    c, s = np.cos(origin[2]), np.sin(origin[2])
    lx, ly = local_pose[:, 0], local_pose[:, 1]
    pose = np.column_stack(
        (
            origin[0] + c * lx - s * ly,
            origin[1] + s * lx + c * ly,
            np.angle(np.exp(1j * (origin[2] + local_pose[:, 2]))),
        )
    )
    n = local_pose.shape[0]
    J_o = np.tile(np.eye(3), (n, 1, 1))
    J_o[:, 0, 2] = -s * lx - c * ly
    J_o[:, 1, 2] = c * lx - s * ly
    J_x = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    cov = J_o @ origin_cov @ J_o.transpose(0, 2, 1) + J_x @ local_cov @ J_x.T
    return pose, cov


class GlobalMapScreen:
    """Tests each sighting of a landmark already in the global map against that map, before
    the sub-map filter sees it: the test a single EKF makes against its whole map.

    Why: a sub-map filter holds only the landmarks seen since the last fusion, each from its
    first sighting there, so it gates a sighting against a copy that is no better than one
    measurement and lets through sightings its whole-map counterpart refuses (Dataset 1,
    robot 5 at 59.7 s: NIS 13.4 against the map, 8.8 against the sub-map). The fusion gate
    then sees the sub-map's feature, which such sightings have already pulled along with the
    robot's sub-map pose, and imposes it: the heading the robot carries into the next
    sub-map is wrong and every landmark it adds afterwards is placed wrong (the map of robot
    5 alone turned by 39 deg). The prediction uses the robot's global pose ``o (+) x`` with
    ``J_o P_oo J_o^T + J_x P_xx J_x^T``, the landmark's covariance and its cross-covariance
    with the origin; the sub-map's own features are left out of it, so the test is a little
    looser than the whole-map one.
    """

    def __init__(self, clsf: Clsf, vehicle: int, gate_chi2: float, rb_cov: FloatArray) -> None:
        self._clsf = clsf
        self._vehicle = vehicle
        self._gate = gate_chi2
        self._rb_cov = rb_cov
        self.refused = 0
        self.refresh()

    def refresh(self) -> None:
        """Reads the global map again (after a fusion)."""
        x = self._clsf.state
        p = self._clsf.covariance
        i = self._clsf.origin_index(self._vehicle)
        self._origin = x[i : i + 3].copy()
        self._p_oo = p[i : i + 3, i : i + 3].copy()
        self._index = {
            int(label): self._clsf.feature_index(k)
            for k, label in enumerate(self._clsf.feature_ids)
            if 0 <= label < SIGHTING_LABEL_BASE
        }
        self._x = x
        self._p = p

    def __call__(
        self, ekf: EkfSlam, values: FloatArray, feature_id: IntArray
    ) -> tuple[npt.NDArray[np.bool_], FloatArray]:
        keep = np.ones(feature_id.shape[0], dtype=bool)
        nis = np.full(feature_id.shape[0], np.nan)
        known = [k for k in range(feature_id.shape[0]) if int(feature_id[k]) in self._index]
        if not known:
            return keep, nis
        pose, cov = global_poses(
            self._origin, self._p_oo, ekf.pose[None], ekf.pose_covariance[None]
        )
        g, p_gg = pose[0], cov[0]
        c, s = np.cos(self._origin[2]), np.sin(self._origin[2])
        lx, ly = ekf.pose[0], ekf.pose[1]
        j_o = np.eye(3)
        j_o[0, 2] = -s * lx - c * ly
        j_o[1, 2] = c * lx - s * ly
        i = self._clsf.origin_index(self._vehicle)
        for k in known:
            f = self._index[int(feature_id[k])]
            m = self._x[f : f + 2]
            p_mm = self._p[f : f + 2, f : f + 2]
            p_gm = j_o @ self._p[i : i + 3, f : f + 2]
            dx, dy = m[0] - g[0], m[1] - g[1]
            q = dx * dx + dy * dy
            r = np.sqrt(q)
            h_g = np.array([[-dx / r, -dy / r, 0.0], [dy / q, -dx / q, -1.0]])
            h_m = np.array([[dx / r, dy / r], [-dy / q, dx / q]])
            cross = h_g @ p_gm @ h_m.T
            cov_z = h_g @ p_gg @ h_g.T + h_m @ p_mm @ h_m.T + cross + cross.T + self._rb_cov
            nu = np.array(
                [
                    values[k, 0] - r,
                    np.angle(np.exp(1j * (values[k, 1] - np.arctan2(dy, dx) + g[2]))),
                ]
            )
            nis[k] = float(nu @ np.linalg.solve(cov_z, nu))
            keep[k] = nis[k] <= self._gate
        self.refused += int(np.sum(~keep))
        return keep, nis


def run(
    dataset: MrclamDataset, robots: Sequence[int], settings: EvalSettings
) -> dict[int, RobotRun]:
    from cslam_hil.core.clsf import Clsf, FusionOptions, LocalMap
    from cslam_hil.core.ekf import EkfSlam, EventKind, chi_square_quantile

    started = time.perf_counter()
    fuse_every_ns = round((settings.fuse_every_s or DEFAULT_FUSE_EVERY_S) * 1e9)
    options = ekf_options(settings.noise, settings)
    inputs = {r: robot_inputs(dataset.robots[r], settings) for r in robots}
    start_cov = np.diag(np.square(START_SD))
    clsf = Clsf(
        FusionOptions(
            association="known_ids",
            known_id_reject_chi2=chi_square_quantile(FUSION_GATE_PROBABILITY, 2),
            known_id_reject_min_label=0,
        )
    )
    ekf: dict[int, EkfSlam] = {}
    # The lost-pose recovery of the single-robot mode, in every sub-map filter: a robot whose
    # commanded motion was not executed must not be fused with a heading it cannot correct.
    for r in robots:
        clsf.add_vehicle(r, inputs[r].pose0, start_cov)
        ekf[r] = EkfSlam(options, time_ns=inputs[r].t0_ns)
    rb_cov = np.diag([settings.noise.range_sd_m**2, settings.noise.bearing_sd_rad**2])
    gate = chi_square_quantile(options.individual_gate_probability, 2)
    screens = {r: GlobalMapScreen(clsf, r, gate, rb_cov) for r in robots}
    recovery = {r: LostPoseRecovery(settings.recover_after_gated_scans, screens[r]) for r in robots}

    # Breakpoints: fusion times and (optionally) sighting times, in order.
    t_first = min(inp.t0_ns for inp in inputs.values())
    t_last = max(int(inp.t_ns[-1]) for inp in inputs.values())
    breaks: list[tuple[int, int, tuple[int, int, int, float, float] | None]] = [
        (int(t), 1, None) for t in range(t_first + fuse_every_ns, t_last + 1, fuse_every_ns)
    ]
    if settings.robot_sightings:
        breaks += [(s[0], 0, s) for s in sightings(dataset, robots)]
    breaks.sort(key=lambda b: (b[0], b[1]))
    breaks.append((t_last + 1, 2, None))  # flush the rest

    rec_t: dict[int, list[IntArray]] = {r: [np.array([inputs[r].t0_ns])] for r in robots}
    rec_pose: dict[int, list[FloatArray]] = {r: [inputs[r].pose0[None]] for r in robots}
    rec_cov: dict[int, list[FloatArray]] = {r: [start_cov[None]] for r in robots}
    accepted = dict.fromkeys(robots, 0)
    rejected = dict.fromkeys(robots, 0)
    tried: dict[int, list[_Tried]] = {r: [] for r in robots}
    n_fusions = 0
    sighting_count = 0  # sightings applied (observer's filter accepted the feature)
    sighting_serial = 0
    sighting_labels: list[int] = []
    pairs_refused = 0
    fusion_time_s = 0.0

    def advance(r: int, t_ns: int) -> None:
        """Runs robot r's events before t_ns and records its global poses."""
        inp = inputs[r]
        end = int(np.searchsorted(inp.t_ns, t_ns, side="left"))
        if end > inp.cursor:
            sl = slice(inp.cursor, end)
            outcome, nis, t_rec, local_pose, local_cov = recovery[r].run(
                ekf[r], inp.t_ns[sl], inp.kind[sl], inp.values[sl], inp.feature_id[sl]
            )
            inp.cursor = end
            if t_rec.size:
                o, po = clsf.origin(r)
                pose, cov = global_poses(o, po, local_pose, local_cov)
                rec_t[r].append(t_rec)
                rec_pose[r].append(pose)
                rec_cov[r].append(cov)
            rb = inp.kind[sl] == int(EventKind.RANGE_BEARING)
            codes = outcome[rb]
            applied = (codes == 0) | (codes == 1)
            tried[r].append((inp.t_ns[sl][rb], inp.feature_id[sl][rb], nis[rb], applied))
            ok = int(np.sum(applied))
            accepted[r] += ok
            rejected[r] += int(codes.size) - ok
        if t_ns > ekf[r].time_ns and t_ns >= inp.t0_ns:
            ekf[r].advance_to(t_ns)

    for t_b, what, sighting in breaks:
        active = [r for r in robots if inputs[r].t0_ns <= t_b]
        for r in active:
            advance(r, t_b)
        if what == 0 and sighting is not None:
            _, a, b, rng_m, bearing = sighting
            if a not in active or b not in active:
                continue
            label = SIGHTING_LABEL_BASE + sighting_serial
            sighting_serial += 1
            res_a = ekf[a].update_range_bearing([[rng_m, bearing]], [label], rb_cov)
            if not res_a[0].accepted:
                continue
            _clone_position(ekf[b], label)
            sighting_labels.append(label)
            sighting_count += 1
        elif what == 1:
            maps = []
            for r in active:
                e = ekf[r]
                maps.append(
                    LocalMap.from_filter_state(
                        r, e.state, e.covariance, e.feature_ids, e.vehicle_state_dim
                    )
                )
            summary = clsf.fuse(maps)
            fusion_time_s += summary.elapsed_s
            n_fusions += 1
            pairs_refused += summary.known_id_rejected
            if sighting_labels:
                # A refused sighting's local feature is already gone: the clone left over
                # is one feature, a fused pair is one feature too.
                clsf.marginalize_features(sighting_labels)
                sighting_labels = []
            for r in active:
                ekf[r].reset_submap()
            for screen in screens.values():
                screen.refresh()

    runtime = time.perf_counter() - started
    ids = clsf.feature_ids
    positions = clsf.feature_positions()
    landmarks = {int(i): positions[k] for k, i in enumerate(ids) if 0 <= i < SIGHTING_LABEL_BASE}
    out: dict[int, RobotRun] = {}
    for r in robots:
        out[r] = RobotRun(
            t_ns=np.concatenate(rec_t[r]),
            pose=np.vstack(rec_pose[r]),
            pose_covariance=np.concatenate(rec_cov[r]),
            landmarks_xy=landmarks,
            updates_accepted=accepted[r],
            updates_rejected=rejected[r],
            runtime_s=runtime,
            extra={
                "fusions": n_fusions,
                "fuse_every_s": fuse_every_ns * 1e-9,
                "fusion_time_s": fusion_time_s,
                "robot_sightings": settings.robot_sightings,
                "sightings_applied": sighting_count,
                "fusion_pairs_refused": pairs_refused,
                "recoveries": recovery[r].recoveries,
                "refused_against_global_map": screens[r].refused,
            },
            updates=_update_log(tried[r]),
        )
    return out


def _clone_position(ekf: object, label: int) -> None:
    """Appends a copy of the robot's own position as a feature labelled ``label``: the state
    augmentation m = t_v (its covariance rows are the position's, correlation one)."""
    from cslam_hil.core.ekf import EkfSlam

    assert isinstance(ekf, EkfSlam)
    x = ekf.state
    p = ekf.covariance
    n = x.shape[0]
    x_new = np.concatenate((x, x[:2]))
    p_new = np.zeros((n + 2, n + 2))
    p_new[:n, :n] = p
    p_new[n:, :n] = p[:2, :]
    p_new[:n, n:] = p[:, :2]
    # A 1e-8 m^2 (0.1 mm) jitter keeps the augmented covariance numerically positive
    # definite for the filter's check; the copy is otherwise exact.
    p_new[n:, n:] = p[:2, :2] + 1e-8 * np.eye(2)
    ids = np.concatenate((ekf.feature_ids, [label]))
    confirmed = np.concatenate((ekf.feature_confirmed, [True]))
    ekf.set_state(x_new, p_new, ids, confirmed)


# One robot's range-bearing events of one run() call: times, subjects, NIS, applied.
_Tried = tuple[IntArray, IntArray, FloatArray, npt.NDArray[np.bool_]]


def _update_log(tried: list[_Tried]) -> UpdateLog | None:
    if not tried:
        return None
    t, subject, nis, applied = (np.concatenate([c[k] for c in tried]) for k in range(4))
    return UpdateLog(
        t.astype(np.int64), subject.astype(np.int64), nis.astype(np.float64), applied.astype(bool)
    )
