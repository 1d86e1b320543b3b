"""Mode ``centralized``: one joint EKF over all listed robots and all landmarks, the
reference that CLSF approximates (every measurement of every robot updates one state
``[x_1, ..., x_N, m_1, ..., m_K]`` with full covariance).

Same models and noise as modes ``ekf`` and ``clsf``: a unicycle driven by the commanded
speed and turn rate with white input noise (``NoiseParameters``), range-bearing to the
landmarks with known ids, NIS-gated at the chi-square(2) ``GATE_PROBABILITY`` quantile.
With ``robot_sightings`` a sighting of robot b by robot a is a range-bearing measurement of
b's position from a's pose, an update of both robots' states.

Prediction is lazy: a robot is only integrated up to the time of a measurement that involves
it, since its motion touches only its own rows of the covariance. Between two such times its
odometry is integrated exactly (``eval.unicycle``: constant-input arcs) and the step
Jacobians compose in closed form, ``F = [[1, 0, -(y_k - y_0)], [0, 1, x_k - x_0], [0, 0, 1]]``
with the accumulated input noise ``Q_k`` of ``propagate_unicycle_covariance``; so the joint
covariance is updated once per measurement, not once per odometry sample.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from cslam_hil.datasets.mrclam import MrclamDataset
from cslam_hil.eval.mrclam.clsf import sightings
from cslam_hil.eval.mrclam.ekf import START_SD
from cslam_hil.eval.mrclam.start import start_state
from cslam_hil.eval.types import EvalSettings, RobotRun, UpdateLog
from cslam_hil.eval.unicycle import integrate_unicycle, propagate_unicycle_covariance

__all__ = ["GATE_PROBABILITY", "SIGHTING_GATE_PROBABILITY", "JointEkf", "run"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

# The same gate as mode ekf's known-id updates (EkfSlamOptions.individual_gate_probability).
GATE_PROBABILITY = 0.99
SIGHTING_GATE_PROBABILITY = 0.999


class JointEkf:
    """Joint EKF state of several unicycle robots and point landmarks."""

    def __init__(self, robots: Sequence[int], poses: Sequence[FloatArray], cov0: FloatArray):
        self.robots = list(robots)
        self.row = {r: 3 * i for i, r in enumerate(self.robots)}
        n = 3 * len(self.robots)
        self.x = np.zeros(n)
        self.p = np.zeros((n, n))
        for r, pose in zip(self.robots, poses, strict=True):
            i = self.row[r]
            self.x[i : i + 3] = pose
            self.p[i : i + 3, i : i + 3] = cov0
        self.landmark: dict[int, int] = {}
        #: NIS of the last update tried (NaN when none was formed).
        self.last_nis = float("nan")

    def predict(self, r: int, pose_end: FloatArray, pose_start: FloatArray, q: FloatArray) -> None:
        """Applies one composed motion of robot r: ``x_r <- pose_end``, ``P <- F P F^T + Q``."""
        i = self.row[r]
        f = np.eye(3)
        f[0, 2] = -(pose_end[1] - pose_start[1])
        f[1, 2] = pose_end[0] - pose_start[0]
        rows = self.p[i : i + 3, :]
        self.p[i : i + 3, :] = f @ rows
        self.p[:, i : i + 3] = self.p[:, i : i + 3] @ f.T
        self.p[i : i + 3, i : i + 3] += q
        self.x[i : i + 3] = pose_end

    def _point_update(
        self, r: int, m_index: int, z: FloatArray, r_cov: FloatArray, gate: float
    ) -> bool:
        """Range-bearing of the point at state index m_index from robot r's pose."""
        self.last_nis = float("nan")
        i = self.row[r]
        px, py, psi = self.x[i : i + 3]
        dx, dy = self.x[m_index] - px, self.x[m_index + 1] - py
        q = dx * dx + dy * dy
        rng = math.sqrt(q)
        if rng < 1e-6:
            return False
        z_hat = np.array([rng, math.atan2(dy, dx) - psi])
        nu = z - z_hat
        nu[1] = math.remainder(nu[1], 2 * math.pi)
        h_x = np.array([[-dx / rng, -dy / rng, 0.0], [dy / q, -dx / q, -1.0]])
        h_m = np.array([[dx / rng, dy / rng], [-dy / q, dx / q]])
        idx = np.r_[i : i + 3, m_index : m_index + 2]
        h = np.hstack((h_x, h_m))
        pht = self.p[:, idx] @ h.T
        s = h @ pht[idx] + r_cov
        s_inv = np.linalg.inv(s)
        self.last_nis = float(nu @ s_inv @ nu)
        if self.last_nis > gate:
            return False
        k = pht @ s_inv
        self.x += k @ nu
        self.x[i + 2] = math.remainder(self.x[i + 2], 2 * math.pi)
        self.p -= k @ pht.T
        self.p = 0.5 * (self.p + self.p.T)
        return True

    def update_landmark(
        self, r: int, label: int, z: FloatArray, r_cov: FloatArray, gate: float
    ) -> bool:
        if label in self.landmark:
            return self._point_update(r, self.landmark[label], z, r_cov, gate)
        self.last_nis = float("nan")
        i = self.row[r]
        px, py, psi = self.x[i : i + 3]
        rng, b = z
        c, s = math.cos(psi + b), math.sin(psi + b)
        m = np.array([px + rng * c, py + rng * s])
        j_x = np.array([[1.0, 0.0, -rng * s], [0.0, 1.0, rng * c]])
        j_z = np.array([[c, -rng * s], [s, rng * c]])
        n = self.x.size
        p = np.zeros((n + 2, n + 2))
        p[:n, :n] = self.p
        cross = j_x @ self.p[i : i + 3, :]
        p[n:, :n] = cross
        p[:n, n:] = cross.T
        p[n:, n:] = j_x @ self.p[i : i + 3, i : i + 3] @ j_x.T + j_z @ r_cov @ j_z.T
        self.p = p
        self.x = np.concatenate((self.x, m))
        self.landmark[label] = n
        return True

    def update_sighting(
        self, a: int, b: int, z: FloatArray, r_cov: FloatArray, gate: float
    ) -> bool:
        return self._point_update(a, self.row[b], z, r_cov, gate)


def run(
    dataset: MrclamDataset, robots: Sequence[int], settings: EvalSettings
) -> dict[int, RobotRun]:
    from cslam_hil.core.ekf import chi_square_quantile

    started = time.perf_counter()
    noise = settings.noise
    r_cov = np.diag([noise.range_sd_m**2, noise.bearing_sd_rad**2])
    gate = chi_square_quantile(GATE_PROBABILITY, 2)
    sighting_gate = chi_square_quantile(SIGHTING_GATE_PROBABILITY, 2)
    starts = {r: start_state(dataset.robots[r]) for r in robots}
    cov0 = np.diag(np.square(START_SD))
    ekf = JointEkf(robots, [starts[r][1] for r in robots], cov0)
    t_now = {r: starts[r][0] for r in robots}
    # The commands' lead: each command acts this much after its stamp.
    delay_ns = round(settings.delay_s * 1e9)

    # Measurement events of all robots: (t_ns, order, robot, label or target, range, bearing).
    events: list[tuple[int, int, int, int, float, float]] = []
    for r in robots:
        lm = dataset.robots[r].landmarks
        keep = lm.t_ns >= starts[r][0]
        for t, s, rg, br in zip(
            lm.t_ns[keep], lm.subject[keep], lm.range_m[keep], lm.bearing_rad[keep], strict=True
        ):
            events.append((int(t), 0, r, int(s), float(rg), float(br)))
    if settings.robot_sightings:
        for t, a, b, rg, br in sightings(dataset, robots):
            if t >= max(starts[a][0], starts[b][0]):
                events.append((t, 1, a, b, rg, br))
    events.sort()

    rec_t: dict[int, list[IntArray]] = {r: [np.array([starts[r][0]])] for r in robots}
    rec_pose: dict[int, list[FloatArray]] = {r: [starts[r][1][None]] for r in robots}
    rec_cov: dict[int, list[FloatArray]] = {r: [cov0[None]] for r in robots}
    accepted = dict.fromkeys(robots, 0)
    rejected = dict.fromkeys(robots, 0)
    sight_ok = 0
    tried: dict[int, list[tuple[int, int, float, bool]]] = {r: [] for r in robots}
    sight_rejected = 0

    def advance(r: int, t_ns: int) -> None:
        if t_ns <= t_now[r]:
            return
        log = dataset.robots[r]
        t_odo = log.odometry_t_ns + delay_ns
        lo = max(int(np.searchsorted(t_odo, t_now[r], side="right")) - 1, 0)
        hi = int(np.searchsorted(t_odo, t_ns, side="left"))
        sl = slice(lo, max(hi, lo + 1))
        i = ekf.row[r]
        pose0 = ekf.x[i : i + 3].copy()
        bounds, poses = integrate_unicycle(
            t_now[r], pose0, t_odo[sl], log.odometry_v_mps[sl], log.odometry_omega_radps[sl], t_ns
        )
        q = propagate_unicycle_covariance(bounds, poses, noise)
        p_rr = ekf.p[i : i + 3, i : i + 3].copy()
        f = np.tile(np.eye(3), (poses.shape[0], 1, 1))
        f[:, 0, 2] = -(poses[:, 1] - pose0[1])
        f[:, 1, 2] = poses[:, 0] - pose0[0]
        covs = f @ p_rr @ f.transpose(0, 2, 1) + q
        ekf.predict(r, poses[-1], pose0, q[-1])
        rec_t[r].append(bounds[1:])
        rec_pose[r].append(poses[1:])
        rec_cov[r].append(covs[1:])
        t_now[r] = t_ns

    for t, kind, r, other, rg, br in events:
        z = np.array([rg, br])
        if kind == 0:
            advance(r, t)
            ok = ekf.update_landmark(r, other, z, r_cov, gate)
            tried[r].append((t, other, ekf.last_nis, ok))
            accepted[r] += ok
            rejected[r] += not ok
        else:
            advance(r, t)
            advance(other, t)
            ok = ekf.update_sighting(r, other, z, r_cov, sighting_gate)
            sight_ok += ok
            sight_rejected += not ok
    for r in robots:
        advance(r, int(dataset.robots[r].odometry_t_ns[-1]) + delay_ns)
        # Poses recorded before later updates are the filter's estimates at those times.
    runtime = time.perf_counter() - started
    landmarks = {label: ekf.x[k : k + 2].copy() for label, k in ekf.landmark.items()}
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
                "fusions": 0,
                "robot_sightings": settings.robot_sightings,
                "sightings_accepted": sight_ok,
                "sightings_rejected": sight_rejected,
            },
            updates=UpdateLog(
                np.array([u[0] for u in tried[r]], dtype=np.int64),
                np.array([u[1] for u in tried[r]], dtype=np.int64),
                np.array([u[2] for u in tried[r]], dtype=np.float64),
                np.array([u[3] for u in tried[r]], dtype=bool),
            ),
        )
    return out
