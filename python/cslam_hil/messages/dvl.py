"""Doppler velocity log messages: the velocity the estimators use and full PD0 ensembles."""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any

import numpy as np

from cslam_hil.messages._arrays import fields_equal
from cslam_hil.messages.base import Message


class DvlFrame(enum.Enum):
    """Axes of a DVL velocity (RDI EX bits; Water Linked reports ``FRD``).

    BEAM: along beams 1..4. INSTRUMENT: X (beam 1 -> 2), Y (beam 4 -> 3), Z up out of the
    transducer head. SHIP: starboard, forward, up. EARTH: east, north, up. FRD: forward,
    right, down of the DVL body (Water Linked; the vehicle's if a mounting rotation is set).
    """

    BEAM = "beam"
    INSTRUMENT = "instrument"
    SHIP = "ship"
    EARTH = "earth"
    FRD = "frd"


class DvlTracking(enum.Enum):
    BOTTOM = "bottom"
    WATER = "water"


@dataclass(frozen=True, slots=True, kw_only=True)
class DvlVelocity(Message):
    """Velocity of the vehicle over the bottom (or through the water), in ``frame``.

    Always the vehicle's velocity (PD0 bottom track reports the bottom's: parsers negate it).
    ``velocity_mps`` is None when the instrument marked it invalid; ``valid`` says whether
    the three axes are a usable solution. ``beam_ranges_m`` holds each beam's slant range to
    the bottom (None where the beam found none); ``altitude_m`` the vertical range when known.
    ``device_ns`` is the instrument's time of validity (its own clock, UTC when synced).
    """

    velocity_mps: tuple[float, float, float] | None
    frame: DvlFrame
    valid: bool
    tracking: DvlTracking = DvlTracking.BOTTOM
    error_velocity_mps: float | None = None
    figure_of_merit_mps: float | None = None  # Water Linked: ~ velocity standard deviation
    covariance_mps2: tuple[float, ...] | None = None  # 3x3 row-major, (m/s)^2
    altitude_m: float | None = None
    beam_ranges_m: tuple[float | None, ...] = ()
    beam_velocities_mps: tuple[float | None, ...] = ()  # along each beam, when reported
    beam_valid: tuple[bool, ...] = ()
    three_beam_solution: bool | None = None
    speed_of_sound_mps: float | None = None
    temperature_c: float | None = None
    ensemble_number: int | None = None
    status: int | None = None  # instrument status word (Water Linked bit0: overheating)
    source: str = ""  # "PD0", "PD6", "waterlinked"


@dataclass(frozen=True, slots=True, kw_only=True)
class DvlDeadReckoning(Message):
    """The DVL's own integrated position (Water Linked ``position_local``): frame of the last
    reset, x forward, y right, z down; attitude in degrees as the instrument gives it."""

    position_m: tuple[float, float, float]
    std_m: float
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    status: int
    source: str = ""


@dataclass(frozen=True, slots=True, kw_only=True)
class Pd0FixedLeader:
    """RDI PD0 fixed leader (block 0x0000), raw integer units as on the wire."""

    firmware_version: int
    firmware_revision: int
    system_config: int  # u16: LSB frequency/pattern/orientation, MSB beam angle/config
    real_sim_flag: int
    lag_length: int
    num_beams: int
    num_cells: int
    pings_per_ensemble: int
    cell_length_cm: int
    blank_after_transmit_cm: int
    profiling_mode: int
    low_corr_threshold: int
    num_code_repetitions: int
    percent_good_min: int
    error_velocity_max_mm_s: int
    time_between_pings: tuple[int, int, int]  # minutes, seconds, hundredths
    coord_transform: int  # EX byte
    heading_alignment_cdeg: int
    heading_bias_cdeg: int
    sensor_source: int
    sensors_available: int
    bin1_distance_cm: int
    transmit_pulse_length_cm: int
    ref_layer_start_cell: int
    ref_layer_end_cell: int
    false_target_threshold: int
    transmit_lag_distance_cm: int
    cpu_board_serial: int | None = None  # 8 bytes, when the block has them
    system_bandwidth: int | None = None
    system_power: int | None = None
    serial_number: int | None = None
    beam_angle_deg: int | None = None

    @property
    def frequency_khz(self) -> int:
        return (75, 150, 300, 600, 1200, 2400, 38, 0)[self.system_config & 0x07]

    @property
    def upward(self) -> bool:
        return bool(self.system_config & 0x80)

    @property
    def frame(self) -> DvlFrame:
        return (DvlFrame.BEAM, DvlFrame.INSTRUMENT, DvlFrame.SHIP, DvlFrame.EARTH)[
            (self.coord_transform >> 3) & 0x03
        ]


@dataclass(frozen=True, slots=True, kw_only=True)
class Pd0VariableLeader:
    """RDI PD0 variable leader (block 0x0080), raw integer units as on the wire."""

    ensemble_number: int  # including the MSB byte
    rtc: tuple[int, int, int, int, int, int, int]  # yy, mm, dd, hh, mm, ss, hundredths
    bit_result: int
    speed_of_sound_mps: int
    transducer_depth_dm: int
    heading_cdeg: int
    pitch_cdeg: int
    roll_cdeg: int
    salinity_ppt: int
    temperature_cc: int  # hundredths of a degree Celsius
    mpt: tuple[int, int, int]  # minimum pre-ping wait: minutes, seconds, hundredths
    heading_std_deg: int
    pitch_std_ddeg: int  # tenths of a degree
    roll_std_ddeg: int
    adc: tuple[int, ...]  # 8 ADC channels
    error_status: int | None = None  # u32, when present
    pressure_dapa: int | None = None
    pressure_variance_dapa: int | None = None
    rtc_y2k: tuple[int, int, int, int, int, int, int, int] | None = None  # century first


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Pd0BottomTrack:
    """RDI PD0 bottom track (block 0x0600), raw units; velocity is the bottom's (see DVL)."""

    pings_per_ensemble: int
    delay_before_reacquire: int
    corr_mag_min: int
    eval_amp_min: int
    percent_good_min: int
    mode: int
    error_velocity_max_mm_s: int
    range_cm: np.ndarray[Any, Any]  # (4,) u32 incl. MSB bytes when present; 0 = no detection
    velocity_mm_s: np.ndarray[Any, Any]  # (4,) int16, -32768 = bad
    correlation: np.ndarray[Any, Any]  # (4,) u8
    eval_amplitude: np.ndarray[Any, Any]
    percent_good: np.ndarray[Any, Any]
    max_depth_dm: int | None = None

    def __eq__(self, other: object) -> bool:
        return fields_equal(self, other)

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Pd0Ensemble(Message):
    """One Teledyne RDI PD0 ensemble: leaders, profile arrays and bottom track, raw units.

    Profile arrays have shape (num_cells, num_beams); velocities are int16 mm/s in the axes of
    ``fixed.frame`` with -32768 marking bad values. Blocks not present are None.
    ``other_block_ids`` lists the vendor blocks that were skipped by offset.
    """

    fixed: Pd0FixedLeader
    variable: Pd0VariableLeader
    velocity_mm_s: np.ndarray[Any, Any] | None = None
    correlation: np.ndarray[Any, Any] | None = None
    echo_intensity: np.ndarray[Any, Any] | None = None
    percent_good: np.ndarray[Any, Any] | None = None
    status: np.ndarray[Any, Any] | None = None
    bottom_track: Pd0BottomTrack | None = None
    other_block_ids: tuple[int, ...] = ()

    def __eq__(self, other: object) -> bool:
        return fields_equal(self, other)

    __hash__ = None  # type: ignore[assignment]
