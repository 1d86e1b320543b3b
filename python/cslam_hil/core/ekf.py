"""EKF-SLAM for one boat, from the C++ core (``cpp/include/cslam/ekf_slam.h``).

State ``x = [x_m, y_m, psi_rad, (s_uv, s_r), m_1x, m_1y, ...]``: the vehicle pose in the
(sub-)map frame, two odometry scale factors when
:attr:`EkfSlamOptions.estimate_odometry_scale` is on (``vehicle_state_dim`` is then 5,
else 3), then point features, feature ``k`` at ``vehicle_state_dim + 2 k`` (order can change
when features are deleted: :attr:`EkfSlam.feature_ids` names them).

Prediction integrates a body-frame velocity ``(u, v)`` (DVL, or a unicycle ``v`` with lateral
0) and a yaw rate ``r`` (FOG), each arriving at its own rate; updates are GPS position,
absolute heading and range-bearing scans. Every update returns an :class:`UpdateResult`;
a gated measurement is a normal outcome. Misuse (wrong shapes, bad options) raises
``ValueError``. Times are integer nanoseconds.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Literal, NamedTuple

import numpy as np
import numpy.typing as npt

from cslam_hil import _core

__all__ = [
    "AssociationMode",
    "EkfSlam",
    "EkfSlamOptions",
    "EventKind",
    "RunResult",
    "UpdateResult",
    "chi_square_cdf",
    "chi_square_quantile",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
ArrayLike = npt.ArrayLike
AssociationMode = Literal["known", "nearest", "jcbb"]

_ASSOCIATION_CODES: dict[str, int] = {"known": 0, "nearest": 1, "jcbb": 2}


def chi_square_cdf(x: float, dof: int) -> float:
    """P(X <= x) for X ~ chi-square(dof), computed (regularized incomplete gamma)."""
    return float(_core.chi_square_cdf(float(x), int(dof)))


def chi_square_quantile(probability: float, dof: int) -> float:
    """Inverse chi-square CDF: the gate for a given probability and degrees of freedom."""
    return float(_core.chi_square_quantile(float(probability), int(dof)))


@dataclass(frozen=True, slots=True)
class EkfSlamOptions:
    """Mirror of the C++ ``EkfSlamOptions``, field by field (same names, same defaults)."""

    velocity_u_noise_density: float = 0.05
    """White-noise density of the surge velocity input u, m/s/sqrt(Hz)."""
    velocity_v_noise_density: float = 0.05
    """White-noise density of the sway velocity input v, m/s/sqrt(Hz)."""
    yaw_rate_noise_density: float = 0.005
    """White-noise density of the yaw-rate input r, rad/s/sqrt(Hz)."""
    dropout_velocity_noise_density: float = 0.5
    """Velocity noise density while the velocity input is stale or invalid (DVL dropout)."""
    dropout_yaw_rate_noise_density: float = 0.05
    """Yaw-rate noise density while the yaw-rate input is stale or invalid."""
    input_timeout_s: float = 1.0
    """An input older than this (seconds since its stamp) counts as a dropout."""
    max_prediction_step_s: float = 0.1
    """``advance_to`` integrates in steps no longer than this."""
    input_delay_ns: int = 0
    """Inputs take effect this long after their stamp (a known lead of commanded odometry)."""
    range_sigma_m: float = 0.1
    """Range standard deviation, m, when an update gives no covariance."""
    bearing_sigma_rad: float = 0.01
    """Bearing standard deviation, rad, when an update gives no covariance."""
    association: AssociationMode = "nearest"
    """Association used when a scan comes without ids: "known" (ids required), "nearest" or
    "jcbb"."""
    individual_gate_probability: float = 0.99
    """Chi-square(2) probability of the individual-compatibility gate; also the NIS gate of
    known-id range-bearing updates."""
    joint_gate_probability: float = 0.99
    """Chi-square(2p) probability of JCBB's joint-compatibility gate over p pairings."""
    new_feature_gate_probability: float = 0.9999
    """An unassociated observation starts a feature only beyond this chi-square(2) quantile
    from every feature; between the two gates it is "ambiguous"."""
    gps_heading_gate_probability: float = 0.999
    """Chi-square probability of the NIS gate on GPS (2 dof) and heading (1 dof)."""
    gps_antenna_x_m: float = 0.0
    """Body-frame x (forward) of the GPS antenna, m."""
    gps_antenna_y_m: float = 0.0
    """Body-frame y (port) of the GPS antenna, m."""
    promote_after_observations: int = 2
    """A tentative feature is confirmed after this many re-observations."""
    delete_after_misses: int = 3
    """A tentative feature is deleted after this many consecutive predicted-visible misses."""
    delete_confirmed_after_misses: int = 0
    """Same for confirmed features; 0 keeps them for ever."""
    min_range_m: float = 0.0
    """Predicted visible: range at least this, m."""
    max_range_m: float = 1.0e9
    """Predicted visible: range at most this, m."""
    field_of_view_rad: float = 2.0 * math.pi
    """Predicted visible: |bearing| within half of this, rad."""
    jcbb_max_nodes: int = 200000
    """JCBB stops after this many search nodes and keeps the best hypothesis found."""
    estimate_odometry_scale: bool = False
    """Augment the state with scale factors on (u, v) and on r (initially 1)."""
    odometry_scale_initial_sigma: float = 0.1
    """Initial standard deviation of the odometry scale factors."""
    odometry_scale_random_walk: float = 1.0e-4
    """Random-walk density of the scale factors, 1/sqrt(s)."""

    def to_core(self) -> _core.EkfSlamOptions:
        """The C++ options (not validated; :meth:`validate` does that)."""
        if self.association not in _ASSOCIATION_CODES:
            raise ValueError(
                f"EkfSlamOptions.association must be one of {sorted(_ASSOCIATION_CODES)}, "
                f"got {self.association!r}"
            )
        core = _core.EkfSlamOptions()
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "association":
                core.association = _ASSOCIATION_CODES[value]
            else:
                try:
                    setattr(core, f.name, value)
                except TypeError as exc:
                    raise ValueError(
                        f"EkfSlamOptions.{f.name} has the wrong type: {value!r}"
                    ) from exc
        return core

    def validate(self) -> None:
        """Raise ValueError naming the first field that is out of range."""
        self.to_core().validate()


class UpdateResult(NamedTuple):
    """The outcome of one update (an immutable value).

    ``reason`` is one of "accepted", "initialized" (a new feature), "gated" (NIS above the
    gate), "ambiguous" (unknown association: near a feature but not compatible), "non_finite",
    "singular". ``nis`` is NaN when no innovation was formed (initialization, non-finite);
    for "ambiguous" it is the smallest squared Mahalanobis distance to a feature.
    ``feature_id`` is the feature updated or created, None for GPS/heading or no feature.

    A NamedTuple rather than a frozen dataclass because one is built per observation at
    sensor rate, and building a tuple costs a fraction of a dataclass's __init__.
    """

    accepted: bool
    nis: float
    reason: str
    feature_id: int | None


class EventKind(IntEnum):
    """Event kinds of :meth:`EkfSlam.run`; the ``values`` columns for each are listed there."""

    VELOCITY = 0
    YAW_RATE = 1
    ODOMETRY = 2
    GPS = 3
    HEADING = 4
    RANGE_BEARING = 5
    SAMPLE = 6


_REASONS = ("accepted", "initialized", "gated", "ambiguous", "non_finite", "singular")


@dataclass(frozen=True, slots=True)
class RunResult:
    """What :meth:`EkfSlam.run` returns.

    Rows (M of them, one per recorded event, in event order):
    ``t_ns`` (M,) int64, ``event_index`` (M,) int64 (index into the input events),
    ``poses`` (M, 3) float64 (x_m, y_m, psi_rad) after the event,
    ``pose_covariances`` (M, 3, 3) float64.
    Per input event (N of them): ``nis`` (N,) float64 (NaN when not an update or not formed),
    ``outcome`` (N,) int8 (index into :data:`RunResult.REASONS`, -1 when not an update),
    ``feature_id`` (N,) int64 (the feature updated or created, else -1).
    ``counts[kind_name][reason]``: number of updates per event kind and outcome.
    """

    t_ns: IntArray
    event_index: IntArray
    poses: FloatArray
    pose_covariances: FloatArray
    nis: FloatArray
    outcome: npt.NDArray[np.int8]
    feature_id: IntArray
    counts: dict[str, dict[str, int]]

    REASONS = _REASONS


def _update_result(r: tuple[bool, float, str, int | None]) -> UpdateResult:
    return UpdateResult(*r)


def _matrix(value: ArrayLike, shape: tuple[int, ...], name: str) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    return arr


class EkfSlam:
    """EKF-SLAM for one vehicle: pose (+ optional odometry scales) and point features.

    ``EkfSlam(options, pose=(x, y, psi), pose_covariance=3x3, time_ns=0)``.
    """

    def __init__(
        self,
        options: EkfSlamOptions | None = None,
        pose: ArrayLike = (0.0, 0.0, 0.0),
        pose_covariance: ArrayLike | None = None,
        time_ns: int = 0,
    ) -> None:
        self._options = options if options is not None else EkfSlamOptions()
        core_options = self._options.to_core()
        cov = np.zeros((3, 3)) if pose_covariance is None else pose_covariance
        o = self._options
        self._default_rb_covariance = np.diag([o.range_sigma_m**2, o.bearing_sigma_rad**2])
        self._filter = _core.EkfSlam(
            core_options,
            _matrix(pose, (3,), "pose"),
            _matrix(cov, (3, 3), "pose_covariance"),
            int(time_ns),
        )

    @property
    def options(self) -> EkfSlamOptions:
        return self._options

    # --- prediction ----------------------------------------------------------------------

    def predict(
        self, dt_s: float, velocity_body_mps: ArrayLike = (0.0, 0.0), yaw_rate_radps: float = 0.0
    ) -> None:
        """One prediction step of ``dt_s`` with body velocity (u, v) and yaw rate r."""
        self._filter.predict(
            float(dt_s),
            _matrix(velocity_body_mps, (2,), "velocity_body_mps"),
            float(yaw_rate_radps),
        )

    def set_velocity(self, t_ns: int, u_mps: float, v_mps: float, valid: bool = True) -> None:
        """Body-frame velocity input, held from ``t_ns`` (+ input_delay_ns) until the next."""
        self._filter.set_velocity(int(t_ns), float(u_mps), float(v_mps), bool(valid))

    def set_yaw_rate(self, t_ns: int, r_radps: float, valid: bool = True) -> None:
        """Yaw-rate input, held from ``t_ns`` (+ input_delay_ns) until the next."""
        self._filter.set_yaw_rate(int(t_ns), float(r_radps), bool(valid))

    def advance_to(self, t_ns: int) -> None:
        """Integrate the latest inputs up to ``t_ns`` (earlier times do nothing; see health)."""
        self._filter.advance_to(int(t_ns))

    # --- updates -------------------------------------------------------------------------

    def update_gps(self, position_enu_m: ArrayLike, covariance_m2: ArrayLike) -> UpdateResult:
        """GPS antenna position (E, N) in the map frame with its 2x2 covariance (m^2)."""
        return _update_result(
            self._filter.update_gps(
                _matrix(position_enu_m, (2,), "position_enu_m"),
                _matrix(covariance_m2, (2, 2), "covariance_m2"),
            )
        )

    def update_heading(self, psi_rad: float, variance_rad2: float) -> UpdateResult:
        """Absolute heading (rad, counter-clockwise from east) with its variance (rad^2)."""
        return _update_result(self._filter.update_heading(float(psi_rad), float(variance_rad2)))

    def _rb_covariance(self, covariance: ArrayLike | None, n: int) -> FloatArray:
        """The scan's covariance as (2, 2) (shared by every row) or (n, 2, 2) (one per row)."""
        if covariance is None:
            return self._default_rb_covariance
        if (
            isinstance(covariance, np.ndarray)
            and covariance.dtype == np.float64
            and covariance.shape == (2, 2)
        ):
            return covariance
        c = np.asarray(covariance, dtype=np.float64)
        if c.shape != (2, 2) and c.shape != (n, 2, 2):
            raise ValueError(
                f"covariance must have shape (2, 2) (shared by the scan) or ({n}, 2, 2) (one per "
                f"observation), got {c.shape}"
            )
        return c

    @staticmethod
    def _observations(observations: ArrayLike) -> FloatArray:
        # Fast path first: this runs once per scan at sensor rate.
        if (
            isinstance(observations, np.ndarray)
            and observations.dtype == np.float64
            and observations.ndim == 2
            and observations.shape[1] == 2
            and observations.flags.c_contiguous
        ):
            return observations
        z = np.asarray(observations, dtype=np.float64)
        if z.ndim == 1 and z.size == 0:
            z = z.reshape(0, 2)
        if z.ndim != 2 or z.shape[1] != 2:
            raise ValueError(
                f"observations must have shape (N, 2) as [range_m, bearing_rad], got {z.shape}"
            )
        return np.ascontiguousarray(z)

    def update_range_bearing(
        self,
        observations: ArrayLike,
        ids: ArrayLike | None = None,
        covariance: ArrayLike | None = None,
    ) -> list[UpdateResult]:
        """One scan: ``observations`` (N, 2) rows ``[range_m, bearing_rad]``.

        ``ids`` (N,) non-negative ints selects known association; None uses
        ``options.association`` ("nearest" or "jcbb"). ``covariance`` is (2, 2), shared by the
        scan, or (N, 2, 2), one per observation: gating, association (JCBB's joint innovation
        covariance gets each row's own on its diagonal), the update and new features use each
        row's own (None: ``diag(range_sigma_m^2, bearing_sigma_rad^2)``). Each must be
        symmetric positive definite (ValueError naming the row). One result per row.
        """
        z = self._observations(observations)
        id_list: list[int] | None = None
        if ids is not None:
            if isinstance(ids, list):
                id_list = ids  # pybind11 checks every entry is an integer
            else:
                id_arr = np.asarray(ids)
                if id_arr.size and id_arr.dtype.kind not in "iu":
                    raise ValueError(f"ids must be integers, got dtype {id_arr.dtype}")
                id_list = id_arr.reshape(-1).tolist() if id_arr.ndim == 1 else None
            if id_list is None or len(id_list) != z.shape[0]:
                raise ValueError(f"ids must have shape ({z.shape[0]},), got {np.shape(ids)}")
        cov = self._rb_covariance(covariance, z.shape[0])
        try:
            if cov.ndim == 2:
                results = self._filter.update_range_bearing(z, id_list, cov)
            else:
                results = self._filter.update_range_bearing_per_row(z, id_list, cov)
        except TypeError as exc:
            raise ValueError(f"ids must be integers: {exc}") from exc
        return [UpdateResult(*r) for r in results]

    def associate(
        self,
        observations: ArrayLike,
        covariance: ArrayLike | None = None,
        mode: Literal["nearest", "jcbb"] = "jcbb",
    ) -> IntArray:
        """Association alone (state unchanged): per observation the matched feature's index
        into :attr:`feature_ids`, or -1. ``covariance`` as in :meth:`update_range_bearing`."""
        if mode not in ("nearest", "jcbb"):
            raise ValueError(f"mode must be 'nearest' or 'jcbb', got {mode!r}")
        z = self._observations(observations)
        cov = self._rb_covariance(covariance, z.shape[0])
        if cov.ndim == 2:
            out = self._filter.associate(z, cov, _ASSOCIATION_CODES[mode])
        else:
            out = self._filter.associate_per_row(z, cov, _ASSOCIATION_CODES[mode])
        return np.asarray(out, dtype=np.int64)

    # --- batch ---------------------------------------------------------------------------

    def run(
        self,
        t_ns: ArrayLike,
        kind: ArrayLike,
        values: ArrayLike,
        feature_id: ArrayLike | None = None,
        record: Iterable[EventKind] | None = None,
    ) -> RunResult:
        """Process a whole time-ordered event list in C++ (GIL released).

        ``t_ns`` (N,) int64 non-decreasing; ``kind`` (N,) :class:`EventKind` values;
        ``values`` (N, 5) float64 with columns per kind:

        - VELOCITY: u_mps, v_mps, invalid (nonzero = dropout)
        - YAW_RATE: r_radps, invalid
        - ODOMETRY: v_mps, omega_radps, invalid (unicycle: u = v, lateral 0, r = omega)
        - GPS: E_m, N_m, var_E_m2, var_N_m2, cov_EN_m2
        - HEADING: psi_rad, var_rad2
        - RANGE_BEARING: range_m, bearing_rad, var_range_m2, var_bearing_rad2 (<= 0: options)
        - SAMPLE: unused (records a pose row only)

        ``feature_id`` (N,) int64: >= 0 gives known association to a range-bearing event, -1
        unknown (None: all unknown). Consecutive range-bearing events with equal ``t_ns`` and the
        same kind of association form one scan, each event with its own variances. Before each
        event the filter advances to its time. ``record``: the kinds after which a pose row is
        recorded (None: every event). See :class:`RunResult` for the layout of the output.
        """
        t = np.ascontiguousarray(np.asarray(t_ns), dtype=np.int64)
        k = np.ascontiguousarray(np.asarray(kind), dtype=np.int32)
        v = np.ascontiguousarray(np.asarray(values), dtype=np.float64)
        if t.ndim != 1:
            raise ValueError(f"t_ns must be 1-D, got shape {t.shape}")
        if k.shape != t.shape:
            raise ValueError(f"kind must have shape {t.shape}, got {k.shape}")
        if v.shape != (t.shape[0], 5):
            raise ValueError(f"values must have shape ({t.shape[0]}, 5), got {v.shape}")
        fid = None
        if feature_id is not None:
            fid = np.ascontiguousarray(np.asarray(feature_id), dtype=np.int64)
            if fid.shape != t.shape:
                raise ValueError(f"feature_id must have shape {t.shape}, got {fid.shape}")
        mask = 0xFFFFFFFF
        if record is not None:
            mask = 0
            for kind_value in record:
                mask |= 1 << int(EventKind(kind_value))
        rows_t, rows_e, poses, covs, nis, outcome, fid_out, raw_counts = self._filter.run(
            t, k, v, fid, mask
        )
        counts = {
            EventKind(int(kind_code)).name: {str(r): int(c) for r, c in per_kind.items()}
            for kind_code, per_kind in raw_counts.items()
        }
        return RunResult(
            t_ns=np.asarray(rows_t, dtype=np.int64),
            event_index=np.asarray(rows_e, dtype=np.int64),
            poses=np.asarray(poses, dtype=np.float64).reshape(-1, 3),
            pose_covariances=np.asarray(covs, dtype=np.float64).reshape(-1, 3, 3),
            nis=np.asarray(nis, dtype=np.float64),
            outcome=np.asarray(outcome, dtype=np.int8),
            feature_id=np.asarray(fid_out, dtype=np.int64),
            counts=counts,
        )

    # --- state ---------------------------------------------------------------------------

    @property
    def time_ns(self) -> int:
        return int(self._filter.time_ns)

    @property
    def vehicle_state_dim(self) -> int:
        """3 (pose) or 5 (pose + odometry scales); features start at this index."""
        return int(self._filter.vehicle_state_dim)

    @property
    def num_features(self) -> int:
        return int(self._filter.num_features)

    @property
    def pose(self) -> FloatArray:
        """(x_m, y_m, psi_rad) in the map frame."""
        return np.asarray(self._filter.pose, dtype=np.float64)

    @property
    def pose_covariance(self) -> FloatArray:
        return np.asarray(self._filter.pose_covariance, dtype=np.float64)

    @property
    def state(self) -> FloatArray:
        return np.asarray(self._filter.state, dtype=np.float64)

    @property
    def covariance(self) -> FloatArray:
        """Full symmetric covariance, (n, n)."""
        return np.asarray(self._filter.covariance, dtype=np.float64)

    @property
    def feature_ids(self) -> IntArray:
        return np.asarray(self._filter.feature_ids, dtype=np.int64)

    @property
    def feature_confirmed(self) -> npt.NDArray[np.bool_]:
        """Per feature: False while tentative (unknown association), True once promoted."""
        return np.asarray(self._filter.feature_confirmed, dtype=np.bool_)

    @property
    def feature_positions(self) -> FloatArray:
        """(K, 2) feature positions in the map frame, in feature_ids order."""
        return np.asarray(self._filter.feature_positions, dtype=np.float64).reshape(-1, 2)

    @property
    def feature_covariances(self) -> FloatArray:
        """(K, 2, 2) marginal covariances of the features."""
        return np.asarray(self._filter.feature_covariances, dtype=np.float64).reshape(-1, 2, 2)

    @property
    def odometry_scale(self) -> FloatArray:
        """(s_uv, s_r): the odometry scale estimates; (1, 1) when not estimated."""
        return np.asarray(self._filter.odometry_scale, dtype=np.float64)

    @property
    def counts(self) -> dict[str, int]:
        """Update outcomes since construction, by reason."""
        return {str(k): int(v) for k, v in self._filter.counts.items()}

    @property
    def health(self) -> dict[str, float]:
        """velocity_dropout_s, yaw_rate_dropout_s (seconds integrated on stale/invalid input),
        late_events, jcbb_budget_hits, deleted_features, promoted_features (counts)."""
        return {str(k): float(v) for k, v in self._filter.health.items()}

    # --- sub-map control (CLSF) ----------------------------------------------------------

    def reset_submap(self) -> None:
        """Open a new sub-map: pose 0, zero pose covariance, no features (time, inputs and
        odometry-scale estimates are kept)."""
        self._filter.reset_submap()

    def set_state(
        self,
        state: ArrayLike,
        covariance: ArrayLike,
        ids: Sequence[int] | ArrayLike,
        confirmed: Sequence[bool] | ArrayLike | None = None,
    ) -> None:
        """Replace the whole state: ``state`` (n,), ``covariance`` (n, n), one id per feature,
        n = vehicle_state_dim + 2 len(ids). ``confirmed`` defaults to all True."""
        id_list = [int(i) for i in np.asarray(ids).reshape(-1)]
        conf = (
            [True] * len(id_list)
            if confirmed is None
            else [bool(c) for c in np.asarray(confirmed).reshape(-1)]
        )
        x = np.asarray(state, dtype=np.float64).reshape(-1)
        n = x.shape[0]
        self._filter.set_state(x, _matrix(covariance, (n, n), "covariance"), id_list, conf)

    # --- bench kernels -------------------------------------------------------------------

    def stream_read_pass(self) -> float:
        """One read-only pass over the stored covariance lower triangle (bench reference)."""
        return float(self._filter.stream_read_pass())

    def stream_read_write_pass(self) -> None:
        """One read+write pass over the stored lower triangle, values unchanged (bench)."""
        self._filter.stream_read_write_pass(1.0, 0.0)
