"""Sensor models: ground truth -> what each device measures, when, with its errors.

Each model turns a boat's :class:`~cslam_hil.sim.trajectories.Truth` into a time-ordered list
of readings (frozen dataclasses below) with the device's rate, noise, biases, dropouts and
own clock. Encoders (``cslam_hil.sim.encoders``) turn readings into the bytes the real device
sends; nothing here knows about bytes.

Error models and where their figures come from (data sheets of the devices named; the
defaults are the typical values, every one is an option):

- GNSS receiver (RTK fixed, NMEA GGA/RMC/GST at 1 Hz): white noise plus a first-order Gauss-Markov
  bias (multipath and atmosphere wander over minutes); outages where the receiver keeps
  talking but reports no fix (quality 0, RMC status V, empty position fields).
- DVL (Teledyne Explorer 600 kHz, PD0 at 5 Hz): per-axis white noise, a scale-factor error
  and a small misalignment fixed per run; loss of bottom lock as a two-state Markov chain
  (velocity invalid, ranges zero), occasional single-beam loss (3-beam solution).
- FOG (KVH DSP-1760, 100 Hz, rate mode): angle random walk, a constant bias plus the vertical
  component of Earth's rotation, which a FOG senses (a real system must compensate it).
- Heading (NMEA HDT/ROT gyrocompass, 1 Hz): heading white noise plus a slow bias.
- Laser (SICK LMS111, 270 deg, 0.5 deg, scanning at 25 Hz and sending every 5th scan):
  range noise, no echo past the maximum range or at grazing incidence, occlusion by the
  barge, buoys and the other boats, random spray returns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from cslam_hil.runtime.geodesy import LocalTangentPlane
from cslam_hil.sim.trajectories import Truth
from cslam_hil.sim.world import HarbourWorld

__all__ = [
    "DvlModel",
    "DvlReading",
    "FogModel",
    "FogReading",
    "GpsModel",
    "GpsReading",
    "HeadingModel",
    "HeadingReading",
    "LaserModel",
    "LaserReading",
]

FloatArray = npt.NDArray[np.float64]

EARTH_RATE_RADPS = 7.2921150e-5
NS_PER_S = 1_000_000_000


def _times_ns(truth: Truth, rate_hz: float, phase_s: float) -> list[int]:
    period_ns = round(NS_PER_S / rate_hz)
    start = round(phase_s * NS_PER_S)
    return list(range(start, int(truth.t_ns[-1]) + 1, period_ns))


def _gauss_markov(
    rng: np.random.Generator, n: int, dt_s: float, tau_s: float, sigma: float, dims: int
) -> FloatArray:
    """First-order Gauss-Markov process with stationary std ``sigma``: b' = -b/tau + w."""
    a = math.exp(-dt_s / tau_s)
    q = sigma * math.sqrt(1.0 - a * a)
    out = np.empty((n, dims))
    b = rng.normal(0.0, sigma, size=dims)
    for k in range(n):
        out[k] = b
        b = a * b + q * rng.standard_normal(dims)
    return out


def _two_state_markov(
    rng: np.random.Generator, n: int, dt_s: float, mean_on_s: float, mean_off_s: float
) -> npt.NDArray[np.bool_]:
    """True while "on"; exponential holding times with the given means."""
    out = np.empty(n, dtype=bool)
    state = True
    p_off = 1.0 - math.exp(-dt_s / mean_on_s) if mean_on_s > 0 else 0.0
    p_on = 1.0 - math.exp(-dt_s / mean_off_s) if mean_off_s > 0 else 1.0
    u = rng.random(n)
    for k in range(n):
        out[k] = state
        state = (u[k] >= p_off) if state else (u[k] < p_on)
    return out


# --- GNSS -----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class GpsReading:
    """One receiver epoch. ``fix`` False: the receiver reports no position."""

    t_ns: int  # epoch of the fix (sim clock = UTC since the scenario start)
    emit_ns: int  # when its sentences leave the receiver
    fix: bool
    lat_deg: float
    lon_deg: float
    alt_m: float
    quality: int  # GGA quality: 0 invalid, 1 GPS, 2 DGPS
    satellites: int
    hdop: float
    sigma_east_m: float  # what GST reports (1-sigma)
    sigma_north_m: float
    sigma_alt_m: float
    speed_mps: float
    course_deg: float  # true course over ground, clockwise from north
    east_m: float  # the reported position in the local ENU frame (for reference)
    north_m: float


@dataclass(frozen=True, slots=True)
class GpsModel:
    rate_hz: float = 1.0
    # An RTK receiver with fixed ambiguities, as survey boats carry, so that GNSS can be the
    # reference (the seed paper's): centimetre-level errors that wander slowly. A DGPS/SBAS
    # receiver is about white 0.4 m, bias 0.3 m, quality 2.
    white_sigma_m: float = 0.02  # per axis, epoch to epoch
    bias_sigma_m: float = 0.015  # per axis, stationary std of the slow wander
    bias_tau_s: float = 300.0
    quality: int = 4  # RTK fixed
    outage_mean_interval_s: float = 150.0  # mean time between outages
    outage_mean_duration_s: float = 8.0
    latency_s: float = 0.06  # sentence output after the epoch
    antenna_height_m: float = 1.5

    def simulate(
        self, truth: Truth, ltp: LocalTangentPlane, rng: np.random.Generator
    ) -> list[GpsReading]:
        times = _times_ns(truth, self.rate_hz, 0.0)
        dt = 1.0 / self.rate_hz
        bias = _gauss_markov(rng, len(times), dt, self.bias_tau_s, self.bias_sigma_m, 2)
        up = _two_state_markov(
            rng, len(times), dt, self.outage_mean_interval_s, self.outage_mean_duration_s
        )
        up[: int(70 * self.rate_hz)] = True  # the first minute (used to anchor) has a fix
        sigma_total = math.hypot(self.white_sigma_m, self.bias_sigma_m)
        out = []
        for k, t in enumerate(times):
            i = truth.index_at(t)
            e = float(truth.x_m[i]) + bias[k, 0] + self.white_sigma_m * rng.standard_normal()
            n = float(truth.y_m[i]) + bias[k, 1] + self.white_sigma_m * rng.standard_normal()
            lat, lon, alt = ltp.to_geodetic(e, n, self.antenna_height_m)
            c, s = math.cos(truth.yaw_rad[i]), math.sin(truth.yaw_rad[i])
            ve = c * truth.u_mps[i] - s * truth.v_mps[i]
            vn = s * truth.u_mps[i] + c * truth.v_mps[i]
            sats = int(rng.integers(9, 14))
            out.append(
                GpsReading(
                    t_ns=t,
                    emit_ns=t + int(self.latency_s * NS_PER_S),
                    fix=bool(up[k]),
                    lat_deg=lat,
                    lon_deg=lon,
                    alt_m=alt,
                    quality=self.quality if up[k] else 0,
                    satellites=sats if up[k] else 0,
                    hdop=round(0.7 + 6.0 / sats, 2) if up[k] else 99.99,
                    sigma_east_m=sigma_total,
                    sigma_north_m=sigma_total,
                    sigma_alt_m=2.0 * sigma_total,
                    speed_mps=math.hypot(ve, vn),
                    course_deg=math.degrees(math.atan2(ve, vn)) % 360.0,
                    east_m=e,
                    north_m=n,
                )
            )
        return out


# --- DVL ------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class DvlReading:
    """One bottom-track ensemble. Velocities are the vehicle's over ground in the DVL's
    frame (x forward, y left, z up); an encoder applies the device's sign conventions."""

    t_ns: int  # ping time (centre), sim clock
    emit_ns: int
    ensemble: int
    bottom_lock: bool
    three_beam: bool  # one beam lost: X/Y/Z valid, error velocity invalid
    velocity_mps: tuple[float, float, float]
    error_velocity_mps: float
    beam_range_m: tuple[float, float, float, float]  # 0 = no detection
    altitude_m: float
    heading_deg: float  # internal compass (poor; left in the leader as devices do)
    temperature_c: float
    sound_speed_mps: float
    device_clock_offset_ns: int  # DVL RTC minus sim clock


@dataclass(frozen=True, slots=True)
class DvlModel:
    rate_hz: float = 5.0
    noise_sigma_mps: float = 0.008  # per axis, ensemble to ensemble
    scale_error_sigma: float = 0.003  # std of the per-run scale-factor error
    misalignment_sigma_rad: float = math.radians(0.15)
    lock_mean_duration_s: float = 90.0
    loss_mean_duration_s: float = 3.0
    beam_loss_probability: float = 0.02
    beam_angle_deg: float = 30.0
    draft_m: float = 0.4
    latency_s: float = 0.03
    clock_offset_s: float = 2.37  # the DVL's RTC is set by hand and runs off UTC

    def simulate(
        self, truth: Truth, world: HarbourWorld, rng: np.random.Generator
    ) -> list[DvlReading]:
        times = _times_ns(truth, self.rate_hz, 0.1)
        dt = 1.0 / self.rate_hz
        scale = 1.0 + self.scale_error_sigma * rng.standard_normal()
        mis = self.misalignment_sigma_rad * rng.standard_normal()
        lock = _two_state_markov(
            rng, len(times), dt, self.lock_mean_duration_s, self.loss_mean_duration_s
        )
        cm, sm = math.cos(mis), math.sin(mis)
        tan_b = math.tan(math.radians(self.beam_angle_deg))
        out = []
        for k, t in enumerate(times):
            i = truth.index_at(t)
            u, v = float(truth.u_mps[i]), float(truth.v_mps[i])
            vx = scale * (cm * u + sm * v) + self.noise_sigma_mps * rng.standard_normal()
            vy = scale * (-sm * u + cm * v) + self.noise_sigma_mps * rng.standard_normal()
            vz = self.noise_sigma_mps * rng.standard_normal()
            x, y = float(truth.x_m[i]), float(truth.y_m[i])
            # A gently undulating seabed so altitude and ranges are not constant.
            alt = world.water_depth_m - self.draft_m + 0.6 * math.sin(0.05 * x) * math.cos(0.04 * y)
            slant = alt / math.cos(math.radians(self.beam_angle_deg))
            ranges = [slant * (1.0 + 0.01 * rng.standard_normal()) for _ in range(4)]
            three = bool(lock[k]) and rng.random() < self.beam_loss_probability
            if three:
                ranges[int(rng.integers(0, 4))] = 0.0
            if not lock[k]:
                ranges = [0.0, 0.0, 0.0, 0.0]
            heading = (90.0 - math.degrees(float(truth.yaw_rad[i]))) % 360.0
            out.append(
                DvlReading(
                    t_ns=t,
                    emit_ns=t + int(self.latency_s * NS_PER_S),
                    ensemble=k + 1,
                    bottom_lock=bool(lock[k]),
                    three_beam=three,
                    velocity_mps=(vx, vy, vz),
                    error_velocity_mps=self.noise_sigma_mps * tan_b * rng.standard_normal(),
                    beam_range_m=(ranges[0], ranges[1], ranges[2], ranges[3]),
                    altitude_m=alt,
                    heading_deg=(heading + 3.0 * rng.standard_normal()) % 360.0,
                    temperature_c=17.5,
                    sound_speed_mps=1515.0,
                    device_clock_offset_ns=int(self.clock_offset_s * NS_PER_S),
                )
            )
        return out


# --- FOG ------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class FogReading:
    """One KVH frame: angular rates about the sensor axes (z up), rad/s."""

    t_ns: int
    emit_ns: int
    rate_radps: tuple[float, float, float]
    sequence: int  # 0..127
    valid: bool
    temperature_c: int


@dataclass(frozen=True, slots=True)
class FogModel:
    rate_hz: float = 100.0
    arw_deg_per_sqrt_h: float = 0.012  # DSP-1760 angle random walk
    bias_sigma_deg_per_h: float = 0.5  # turn-on bias, per run
    sense_earth_rate: bool = True
    latitude_deg: float = 39.56
    roll_pitch_noise_radps: float = 0.01  # wave motion seen by the x/y gyros
    drop_probability: float = 0.0005  # frames lost on the link (a sequence gap)
    latency_s: float = 0.0005

    def simulate(self, truth: Truth, rng: np.random.Generator) -> list[FogReading]:
        times = np.asarray(_times_ns(truth, self.rate_hz, 0.0), dtype=np.int64)
        n = times.shape[0]
        idx = np.clip(np.searchsorted(truth.t_ns, times, side="right") - 1, 0, len(truth) - 1)
        dt = 1.0 / self.rate_hz
        # ARW N [rad/sqrt(s)]: discrete white rate noise std = N / sqrt(dt).
        arw_rad_sqrt_s = math.radians(self.arw_deg_per_sqrt_h) / 60.0
        sigma = arw_rad_sqrt_s / math.sqrt(dt)
        bias = math.radians(self.bias_sigma_deg_per_h) / 3600.0 * rng.standard_normal()
        earth = (
            EARTH_RATE_RADPS * math.sin(math.radians(self.latitude_deg))
            if self.sense_earth_rate
            else 0.0
        )
        rz: FloatArray = truth.r_radps[idx] + bias + earth + sigma * rng.standard_normal(size=(n,))
        rx: FloatArray = self.roll_pitch_noise_radps * rng.standard_normal(size=(n,))
        ry: FloatArray = self.roll_pitch_noise_radps * rng.standard_normal(size=(n,))
        keep: npt.NDArray[np.bool_] = rng.random(size=(n,)) >= self.drop_probability
        lat_ns = int(self.latency_s * NS_PER_S)
        return [
            FogReading(
                t_ns=int(times[k]),
                emit_ns=int(times[k]) + lat_ns,
                rate_radps=(float(rx[k]), float(ry[k]), float(rz[k])),
                sequence=k % 128,
                valid=True,
                temperature_c=36,
            )
            for k in range(n)
            if keep[k]
        ]


# --- heading --------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class HeadingReading:
    t_ns: int
    emit_ns: int
    heading_true_deg: float  # clockwise from north
    rate_of_turn_deg_per_min: float  # positive = bow to starboard


@dataclass(frozen=True, slots=True)
class HeadingModel:
    rate_hz: float = 1.0
    noise_sigma_deg: float = 0.5
    bias_sigma_deg: float = 0.5
    bias_tau_s: float = 600.0
    latency_s: float = 0.02

    def simulate(self, truth: Truth, rng: np.random.Generator) -> list[HeadingReading]:
        times = _times_ns(truth, self.rate_hz, 0.05)
        bias = _gauss_markov(
            rng, len(times), 1.0 / self.rate_hz, self.bias_tau_s, self.bias_sigma_deg, 1
        )
        out = []
        for k, t in enumerate(times):
            i = truth.index_at(t)
            hdg = 90.0 - math.degrees(float(truth.yaw_rad[i])) + float(bias[k, 0])
            hdg += self.noise_sigma_deg * rng.standard_normal()
            rot = -math.degrees(float(truth.r_radps[i])) * 60.0
            out.append(
                HeadingReading(
                    t_ns=t,
                    emit_ns=t + int(self.latency_s * NS_PER_S),
                    heading_true_deg=hdg % 360.0,
                    rate_of_turn_deg_per_min=rot,
                )
            )
        return out


# --- laser ----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class LaserReading:
    """One sent scan: ranges in metres (0 = no echo) at SICK angles (0 deg = right side,
    90 deg = straight ahead), in the order the device sends them."""

    t_ns: int  # start of the scan, sim clock
    emit_ns: int
    ranges_m: FloatArray
    start_angle_deg: float
    step_deg: float
    scan_counter: int
    telegram_counter: int
    time_since_startup_us: int
    transmission_time_us: int
    scan_frequency_hz: float


@dataclass(frozen=True)
class LaserModel:
    scan_frequency_hz: float = 25.0
    output_interval: int = 5  # the device sends every n-th scan (LMDscandatacfg)
    start_angle_deg: float = -45.0
    step_deg: float = 0.5
    n_beams: int = 541
    max_range_m: float = 20.0  # LMS111: 20 m on 10 % reflectivity
    range_sigma_m: float = 0.012
    grazing_limit_deg: float = 82.0  # beams hitting a surface more obliquely see no echo
    dropout_probability: float = 0.01
    spray_probability: float = 0.001
    other_boat_radius_m: float = 1.5
    mount_xy_m: tuple[float, float] = (0.0, 0.0)  # sensor position in the body frame
    latency_s: float = 0.015
    power_up_offset_s: float = 37.2  # sensor switched on before the scenario started
    _angles: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        sick = self.start_angle_deg + self.step_deg * np.arange(self.n_beams)
        object.__setattr__(self, "_angles", np.radians(sick - 90.0))  # body frame, 0 = forward

    def simulate(
        self,
        truth: Truth,
        world: HarbourWorld,
        rng: np.random.Generator,
        others: list[Truth] | None = None,
    ) -> list[LaserReading]:
        period_s = self.output_interval / self.scan_frequency_hz
        times = _times_ns(truth, 1.0 / period_s, 0.02)
        out = []
        for k, t in enumerate(times):
            x, y, yaw = truth.pose_at(t)
            c, s = math.cos(yaw), math.sin(yaw)
            ox = x + c * self.mount_xy_m[0] - s * self.mount_xy_m[1]
            oy = y + s * self.mount_xy_m[0] + c * self.mount_xy_m[1]
            movers = None
            if others:
                movers = np.array(
                    [(*o.pose_at(t)[:2], self.other_boat_radius_m) for o in others], dtype=float
                )
            world_angles = self._angles + yaw
            r = world.raycast(np.array([ox, oy]), world_angles, self.max_range_m, movers)
            hit = np.isfinite(r)
            r = np.where(hit, r + self.range_sigma_m * rng.standard_normal(r.shape), 0.0)
            drop = rng.random(r.shape) < self.dropout_probability
            r[drop] = 0.0
            spray = rng.random(r.shape) < self.spray_probability
            r[spray] = rng.uniform(0.5, 4.0, size=int(np.count_nonzero(spray)))
            r = self._grazing(r, ox, oy, world_angles, world)
            startup_us = int((t / 1e3) + self.power_up_offset_s * 1e6)
            out.append(
                LaserReading(
                    t_ns=t,
                    emit_ns=t + int(self.latency_s * NS_PER_S),
                    ranges_m=np.maximum(r, 0.0),
                    start_angle_deg=self.start_angle_deg,
                    step_deg=self.step_deg,
                    scan_counter=(k * self.output_interval) % 65536,
                    telegram_counter=k % 65536,
                    time_since_startup_us=startup_us % (1 << 32),
                    transmission_time_us=(startup_us + int(self.latency_s * 1e6)) % (1 << 32),
                    scan_frequency_hz=self.scan_frequency_hz,
                )
            )
        return out

    def _grazing(
        self, r: FloatArray, ox: float, oy: float, angles: FloatArray, world: HarbourWorld
    ) -> FloatArray:
        """No echo where a beam meets a barge side at more than the grazing limit."""
        corners = world.barge.corners_enu_m()
        px = ox + r * np.cos(angles)
        py = oy + r * np.sin(angles)
        out = r.copy()
        cos_lim = math.cos(math.radians(self.grazing_limit_deg))
        for j in range(4):
            a, b = corners[j], corners[(j + 1) % 4]
            ex, ey = b[0] - a[0], b[1] - a[1]
            ln = math.hypot(ex, ey)
            nx, ny = -ey / ln, ex / ln
            dist = np.abs((px - a[0]) * nx + (py - a[1]) * ny)
            on = (r > 0) & (dist < 0.05)
            cos_inc = np.abs(np.cos(angles) * nx + np.sin(angles) * ny)
            out[on & (cos_inc < cos_lim)] = 0.0
        return out
