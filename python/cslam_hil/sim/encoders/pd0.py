"""Teledyne RDI PD0 ensembles as an Explorer DVL sends them (bottom track only, no cells).

What an Explorer's ensemble holds for a simulated reading; the byte layout (fixed leader,
variable leader, bottom track, header and checksum) is the driver's
(:mod:`cslam_drivers.dvl.pd0`). Velocities are in ship coordinates (EX bits 4-3 = 10:
starboard, forward, up, error), and, as PD0 bottom track does, the *bottom's* velocity
relative to the instrument: the negative of the vehicle's velocity. Bad values are -32768;
no bottom detection is range 0.
"""

from __future__ import annotations

import time

import numpy as np

from cslam_drivers.dvl import pd0 as rdi
from cslam_hil.messages import Pd0BottomTrack, Pd0FixedLeader, Pd0VariableLeader
from cslam_hil.sim.sensors import DvlReading

__all__ = ["PD0_BAD_VELOCITY", "encode_pd0"]

PD0_BAD_VELOCITY = rdi.BAD_VELOCITY

_FIXED = rdi.encode_fixed_leader(
    Pd0FixedLeader(
        firmware_version=11,  # firmware 11.05 (ExplorerDVL family)
        firmware_revision=5,
        # 600 kHz (011), convex (bit 3), transducer attached (bit 6), down-facing;
        # 30 degree beams (10), 4-beam janus.
        system_config=0x424B,
        real_sim_flag=0,  # real data, not simulated by the instrument
        lag_length=0,
        num_beams=4,
        num_cells=0,  # bottom track only
        pings_per_ensemble=1,
        cell_length_cm=100,
        blank_after_transmit_cm=88,
        profiling_mode=1,
        low_corr_threshold=64,
        num_code_repetitions=5,
        percent_good_min=0,
        error_velocity_max_mm_s=2000,
        time_between_pings=(0, 0, 20),  # 0:00.20
        coord_transform=0b00010111,  # EX: ship coordinates, tilts, 3-beam, bin mapping
        heading_alignment_cdeg=0,
        heading_bias_cdeg=0,
        sensor_source=0x3D,  # sound speed, heading, pitch, roll
        sensors_available=0x3D,
        bin1_distance_cm=0,
        transmit_pulse_length_cm=0,
        ref_layer_start_cell=1,
        ref_layer_end_cell=5,
        false_target_threshold=50,
        transmit_lag_distance_cm=0,
        cpu_board_serial=0x0706050403020107,
        system_bandwidth=0,  # wide
        system_power=255,
        serial_number=20417,
    )
)


def _variable_leader(r: DvlReading, device_utc_ns: int) -> bytes:
    sec, ns = divmod(device_utc_ns, 1_000_000_000)
    tm = time.gmtime(sec)
    return rdi.encode_variable_leader(
        Pd0VariableLeader(
            ensemble_number=r.ensemble & 0xFFFFFF,
            rtc=(
                tm.tm_year % 100,
                tm.tm_mon,
                tm.tm_mday,
                tm.tm_hour,
                tm.tm_min,
                tm.tm_sec,
                ns // 10_000_000,
            ),
            bit_result=0,  # no errors
            speed_of_sound_mps=round(r.sound_speed_mps),
            transducer_depth_dm=4,  # 0.4 m
            heading_cdeg=round(r.heading_deg * 100) % 36000,
            pitch_cdeg=0,  # a flat sea
            roll_cdeg=0,
            salinity_ppt=35,
            temperature_cc=round(r.temperature_c * 100),
            mpt=(0, 0, 0),
            heading_std_deg=0,
            pitch_std_ddeg=0,
            roll_std_ddeg=0,
            adc=(0,) * 8,
            error_status=0,
            pressure_dapa=0,
            pressure_variance_dapa=0,
        )
    )


def _mm(v_mps: float) -> int:
    return max(-32767, min(32767, round(v_mps * 1000.0)))


def _bottom_track(r: DvlReading) -> bytes:
    ranges_cm = [max(0, min(0xFFFFFF, round(x * 100.0))) for x in r.beam_range_m]
    if r.bottom_lock:
        vx, vy, vz = r.velocity_mps  # vehicle over ground in the DVL frame: fwd, left, up
        # Ship frame (starboard, forward, up) of the bottom's motion = -(vehicle's motion).
        vel = [_mm(vy), _mm(-vx), _mm(-vz)]
        vel.append(PD0_BAD_VELOCITY if r.three_beam else _mm(r.error_velocity_mps))
        good = [0 if rc == 0 else 100 for rc in ranges_cm]
        corr = [0 if rc == 0 else 240 for rc in ranges_cm]
    else:
        vel = [PD0_BAD_VELOCITY] * 4
        good = [0, 0, 0, 0]
        corr = [0, 0, 0, 0]
    bt = Pd0BottomTrack(
        pings_per_ensemble=1,
        delay_before_reacquire=0,
        corr_mag_min=220,
        eval_amp_min=30,
        percent_good_min=0,
        mode=5,
        error_velocity_max_mm_s=1000,
        range_cm=np.array(ranges_cm, dtype=np.uint32),
        velocity_mm_s=np.array(vel, dtype=np.int16),
        correlation=np.array(corr, dtype=np.uint8),
        eval_amplitude=np.array([90 if c else 0 for c in corr], dtype=np.uint8),
        percent_good=np.array(good, dtype=np.uint8),
        max_depth_dm=800,
    )
    r1, r2, r3, r4 = (150 if c else 20 for c in corr)  # RSSI: an echo or the noise floor
    return rdi.encode_bottom_track(
        bt, reference_layer_dm=(20, 40, 80), rssi=(r1, r2, r3, r4), gain=1
    )


def encode_pd0(r: DvlReading, utc_ns: int) -> bytes:
    """One PD0 ensemble; ``utc_ns`` is the ping time, the RTC adds the device's offset."""
    return rdi.encode_pd0(
        [_FIXED, _variable_leader(r, utc_ns + r.device_clock_offset_ns), _bottom_track(r)]
    )
