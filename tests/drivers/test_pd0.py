"""Teledyne RDI PD0: real Workhorse / Explorer DVL / Sentinel V files against OOI's decoded
YAML, corrupted files, chunking, and bottom-track physics."""

from __future__ import annotations

import ast
import dataclasses
import itertools
import random
import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cslam_drivers.dvl.pd0 import (
    BAD_VELOCITY,
    Pd0Decoder,
    encode_bottom_track,
    encode_fixed_leader,
    encode_pd0,
    encode_variable_leader,
    parse_pd0,
    pd0_checksum,
)
from cslam_drivers.framing import ParseError
from cslam_hil.messages import DvlFrame, DvlVelocity, Message, Pd0Ensemble, Stamp

# Only computes: runs in the parallel pass of make test (tests/conftest.py).
pytestmark = pytest.mark.cpu_bound

STAMP = Stamp(host_mono_ns=7, host_utc_ns=8)
NTP_UNIX_OFFSET_S = 2_208_988_800  # OOI times are seconds since 1900


def read_oracle(path: Path) -> list[dict[str, Any]]:
    """The OOI YAML files: a list of flat records of numbers, strings and number lists."""
    records: list[dict[str, Any]] = []
    in_data = False
    for line in path.read_text().splitlines():
        if line.startswith("data:"):
            in_data = True
            continue
        if not in_data or not line.strip():
            continue
        text = line.strip()
        if text.startswith("- "):
            records.append({})
            text = text[2:]
        key, _, value = text.partition(":")
        value = value.strip()
        try:
            records[-1][key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            records[-1][key] = value.strip("'")
    return records


def decode_file(path: Path) -> tuple[Pd0Decoder, list[Message]]:
    dec = Pd0Decoder()
    out = dec.feed(path.read_bytes(), STAMP)
    return dec, out + dec.flush(STAMP)


def _bit(value: int | None, bit: int) -> int:
    assert value is not None
    return (value >> bit) & 1


def _col(a: np.ndarray | None, j: int) -> list[int]:  # type: ignore[type-arg]
    assert a is not None
    return [int(x) for x in a[:, j]]


# OOI field name -> our value. Bit layouts: RDI WorkHorse Commands and Output Data Format.
FIELDS: dict[str, Callable[[Pd0Ensemble], Any]] = {
    "firmware_version": lambda e: e.fixed.firmware_version,
    "firmware_revision": lambda e: e.fixed.firmware_revision,
    "sysconfig_frequency": lambda e: e.fixed.frequency_khz,
    "sysconfig_beam_pattern": lambda e: _bit(e.fixed.system_config, 3),
    "sysconfig_sensor_config": lambda e: (e.fixed.system_config >> 4) & 3,
    "sysconfig_head_attached": lambda e: _bit(e.fixed.system_config, 6),
    "sysconfig_vertical_orientation": lambda e: int(e.fixed.upward),
    "sysconfig_beam_angle": lambda e: (e.fixed.system_config >> 8) & 3,
    "sysconfig_beam_config": lambda e: (e.fixed.system_config >> 12) & 0xF,
    "data_flag": lambda e: e.fixed.real_sim_flag,
    "lag_length": lambda e: e.fixed.lag_length,
    "num_beams": lambda e: e.fixed.num_beams,
    "num_cells": lambda e: e.fixed.num_cells,
    "pings_per_ensemble": lambda e: e.fixed.pings_per_ensemble,
    "cell_length": lambda e: e.fixed.cell_length_cm,
    "blank_after_transmit": lambda e: e.fixed.blank_after_transmit_cm,
    "signal_processing_mode": lambda e: e.fixed.profiling_mode,
    "low_corr_threshold": lambda e: e.fixed.low_corr_threshold,
    "num_code_repetitions": lambda e: e.fixed.num_code_repetitions,
    "percent_good_min": lambda e: e.fixed.percent_good_min,
    "error_vel_threshold": lambda e: e.fixed.error_velocity_max_mm_s,
    "time_per_ping_minutes": lambda e: e.fixed.time_between_pings[0],
    "time_per_ping_seconds": lambda e: (
        e.fixed.time_between_pings[1] + e.fixed.time_between_pings[2] / 100.0
    ),
    "coord_transform_type": lambda e: (e.fixed.coord_transform >> 3) & 3,
    "coord_transform_tilts": lambda e: _bit(e.fixed.coord_transform, 2),
    "coord_transform_beams": lambda e: _bit(e.fixed.coord_transform, 1),
    "coord_transform_mapping": lambda e: _bit(e.fixed.coord_transform, 0),
    "heading_alignment": lambda e: e.fixed.heading_alignment_cdeg,
    "heading_bias": lambda e: e.fixed.heading_bias_cdeg,
    **{
        f"sensor_source_{name}": (lambda e, b=bit: _bit(e.fixed.sensor_source, b))
        for name, bit in (
            ("speed", 6),
            ("depth", 5),
            ("heading", 4),
            ("pitch", 3),
            ("roll", 2),
            ("conductivity", 1),
            ("temperature", 0),
        )
    },
    **{
        f"sensor_available_{name}": (lambda e, b=bit: _bit(e.fixed.sensors_available, b))
        for name, bit in (
            ("speed", 6),
            ("depth", 5),
            ("heading", 4),
            ("pitch", 3),
            ("roll", 2),
            ("conductivity", 1),
            ("temperature", 0),
        )
    },
    "bin_1_distance": lambda e: e.fixed.bin1_distance_cm,
    "transmit_pulse_length": lambda e: e.fixed.transmit_pulse_length_cm,
    "reference_layer_start": lambda e: e.fixed.ref_layer_start_cell,
    "reference_layer_stop": lambda e: e.fixed.ref_layer_end_cell,
    "false_target_threshold": lambda e: e.fixed.false_target_threshold,
    "transmit_lag_distance": lambda e: e.fixed.transmit_lag_distance_cm,
    "cpu_board_serial_number": lambda e: e.fixed.cpu_board_serial,
    "system_bandwidth": lambda e: e.fixed.system_bandwidth,
    "system_power": lambda e: e.fixed.system_power,
    "serial_number": lambda e: e.fixed.serial_number,
    "beam_angle": lambda e: e.fixed.beam_angle_deg,
    "ensemble_number": lambda e: e.variable.ensemble_number,
    "real_time_clock": lambda e: list(e.variable.rtc),
    "ensemble_start_time": lambda e: e.device_ns,
    "ensemble_number_increment": lambda e: e.variable.ensemble_number >> 16,
    "bit_result_demod_1": lambda e: _bit(e.variable.bit_result, 4),
    "bit_result_demod_0": lambda e: _bit(e.variable.bit_result, 3),
    "bit_result_timing": lambda e: _bit(e.variable.bit_result, 1),
    "speed_of_sound": lambda e: e.variable.speed_of_sound_mps,
    "transducer_depth": lambda e: e.variable.transducer_depth_dm,
    "heading": lambda e: e.variable.heading_cdeg,
    "pitch": lambda e: e.variable.pitch_cdeg,
    "roll": lambda e: e.variable.roll_cdeg,
    "salinity": lambda e: e.variable.salinity_ppt,
    "temperature": lambda e: e.variable.temperature_cc,
    "mpt_minutes": lambda e: e.variable.mpt[0],
    "mpt_seconds": lambda e: e.variable.mpt[1] + e.variable.mpt[2] / 100.0,
    "heading_stdev": lambda e: e.variable.heading_std_deg,
    "pitch_stdev": lambda e: e.variable.pitch_std_ddeg,
    "roll_stdev": lambda e: e.variable.roll_std_ddeg,
    **{
        f"adc_{name}": (lambda e, i=i: e.variable.adc[i])
        for i, name in enumerate(
            (
                "transmit_current",
                "transmit_voltage",
                "ambient_temp",
                "pressure_plus",
                "pressure_minus",
                "attitude_temp",
                "attitude",
                "contamination_sensor",
            )
        )
    },
    **{
        name: (lambda e, b=bit: _bit(e.variable.error_status, b))
        for name, bit in (
            ("bus_error_exception", 0),
            ("address_error_exception", 1),
            ("illegal_instruction_exception", 2),
            ("zero_divide_instruction", 3),
            ("emulator_exception", 4),
            ("unassigned_exception", 5),
            ("watchdog_restart_occurred", 6),
            ("battery_saver_power", 7),
            ("pinging", 8),
            ("cold_wakeup_occurred", 14),
            ("unknown_wakeup_occurred", 15),
            ("clock_read_error", 16),
            ("unexpected_alarm", 17),
            ("clock_jump_forward", 18),
            ("clock_jump_backward", 19),
            ("power_fail", 27),
            ("spurious_dsp_interrupt", 28),
            ("spurious_uart_interrupt", 29),
            ("spurious_clock_interrupt", 30),
            ("level_7_interrupt", 31),
        )
    },
    "pressure": lambda e: e.variable.pressure_dapa,
    "pressure_variance": lambda e: e.variable.pressure_variance_dapa,
    "real_time_clock_2": lambda e: list(e.variable.rtc_y2k or ()),
    "water_velocity_east": lambda e: _col(e.velocity_mm_s, 0),
    "water_velocity_north": lambda e: _col(e.velocity_mm_s, 1),
    "water_velocity_up": lambda e: _col(e.velocity_mm_s, 2),
    "error_velocity": lambda e: _col(e.velocity_mm_s, 3),
    **{
        f"correlation_magnitude_beam{b}": (lambda e, j=b - 1: _col(e.correlation, j))
        for b in (1, 2, 3, 4)
    },
    **{
        f"echo_intensity_beam{b}": (lambda e, j=b - 1: _col(e.echo_intensity, j))
        for b in (1, 2, 3, 4)
    },
    "percent_good_3beam": lambda e: _col(e.percent_good, 0),
    "percent_transforms_reject": lambda e: _col(e.percent_good, 1),
    "percent_bad_beams": lambda e: _col(e.percent_good, 2),
    "percent_good_4beam": lambda e: _col(e.percent_good, 3),
}
# Fields OOI derives or names that are not in the ensemble bytes as one value.
NOT_COMPARED = {"_index", "particle_object", "particle_type", "low_latency_trigger"}
TIME_FIELDS = {"internal_timestamp", "ensemble_start_time", "ensemble_start_time_2"}

ORACLES = [
    ("ooi_glider_explorer_dvl/LA101636_20.PD0", "ooi_glider_explorer_dvl/LA101636_20.yml"),
    ("ooi_glider_explorer_dvl/LB180210_50.PD0", "ooi_glider_explorer_dvl/LB180210_50.yml"),
    ("ooi_moored_adcp/ADCP_CCE1T_20.000", "ooi_moored_adcp/ADCP_CCE1T_20.yml"),
    ("ooi_moored_adcp/ADCP_data_20130702.000", "ooi_moored_adcp/ADCP_data_20130702.yml"),
]


@pytest.mark.parametrize(("pd0", "yml"), ORACLES)
def test_pd0_matches_ooi_oracle_field_by_field(shared_data: Path, pd0: str, yml: str) -> None:
    root = shared_data / "rdi_pd0"
    assert_matches_oracle(root / pd0, root / yml)


def test_repository_capture_matches_its_ooi_records(test_data: Path) -> None:
    # The first four ensembles of LA101636_20.PD0 and their records (tests/data/pd0).
    assert_matches_oracle(test_data / "pd0" / "good.pd0", test_data / "pd0" / "good.yml")


def assert_matches_oracle(pd0: Path, yml: Path) -> None:
    expected = read_oracle(yml)
    dec, messages = decode_file(pd0)
    ensembles = [m for m in messages if isinstance(m, Pd0Ensemble)]
    assert len(ensembles) == len(expected)
    assert dec.stats.errors == 0
    compared = 0
    for ens, want in zip(ensembles, expected, strict=True):
        for key, value in want.items():
            if key in NOT_COMPARED:
                continue
            if key in TIME_FIELDS:
                assert ens.device_ns is not None
                got_s = ens.device_ns / 1e9 + NTP_UNIX_OFFSET_S
                assert got_s == pytest.approx(value, abs=1e-3), key
            else:
                got = FIELDS[key](ens)
                if isinstance(value, float):
                    assert got == pytest.approx(value, abs=1e-9), (key, want["_index"])
                else:
                    assert got == value, (key, want["_index"])
            compared += 1
    assert compared > 100 * len(expected)


@pytest.mark.parametrize(
    ("name", "intact", "bad"),
    [
        ("ooi_glider_explorer_dvl/LB180210_3_corrupted.PD0", 2, 1),
        ("ooi_moored_adcp/ADCP_data_Corrupted.000", 1, 1),
    ],
)
def test_corrupted_files_yield_every_intact_ensemble(
    shared_data: Path, name: str, intact: int, bad: int
) -> None:
    root = shared_data / "rdi_pd0"
    dec, messages = decode_file(root / name)
    ensembles = [m for m in messages if isinstance(m, Pd0Ensemble)]
    assert len(ensembles) == intact
    assert dec.stats.error_kinds == {"checksum mismatch": bad}
    # The intact ones are the ensembles whose checksum holds, found independently here.
    data = (root / name).read_bytes()
    good = []
    pos = data.find(b"\x7f\x7f")
    while 0 <= pos < len(data) - 4:
        n = int.from_bytes(data[pos + 2 : pos + 4], "little")
        frame = data[pos : pos + n + 2]
        if len(frame) == n + 2 and pd0_checksum(frame, n) == int.from_bytes(frame[n:], "little"):
            good.append(parse_pd0(frame, STAMP).variable.ensemble_number)
            pos = data.find(b"\x7f\x7f", pos + n + 2)
        else:
            pos = data.find(b"\x7f\x7f", pos + 1)
    assert [e.variable.ensemble_number for e in ensembles] == good


def test_corrupted_glider_file_matches_the_intact_file_elsewhere(shared_data: Path) -> None:
    root = shared_data / "rdi_pd0" / "ooi_glider_explorer_dvl"
    _, clean = decode_file(root / "LB180210_3.PD0")
    _, corrupted = decode_file(root / "LB180210_3_corrupted.PD0")
    clean_ens = {m.variable.ensemble_number: m for m in clean if isinstance(m, Pd0Ensemble)}
    for m in corrupted:
        assert isinstance(m, Pd0Ensemble)
        assert m == clean_ens[m.variable.ensemble_number]


ALL_FILES = [
    ("oce/adp_rdi.000", 9),
    ("oce/adp_sentinel_v.pd0", 444),
    ("ooi_glider_explorer_dvl/LA100204.PD0", 107),
    ("ooi_glider_explorer_dvl/LA101636_20.PD0", 20),
    ("ooi_glider_explorer_dvl/LA281913.PD0", 19),
    ("ooi_glider_explorer_dvl/LB180210_3.PD0", 3),
    ("ooi_glider_explorer_dvl/LB180210_50.PD0", 50),
    ("ooi_moored_adcp/ADCP_CCE1T_20.000", 20),
    ("ooi_moored_adcp/ADCP_data_20130702.000", 1),
]


@pytest.mark.parametrize(("name", "count"), ALL_FILES)
def test_every_pd0_file_decodes_the_same_whatever_the_chunking(
    shared_data: Path, name: str, count: int
) -> None:
    data = (shared_data / "rdi_pd0" / name).read_bytes()
    dec, whole = decode_file(shared_data / "rdi_pd0" / name)
    assert sum(isinstance(m, Pd0Ensemble) for m in whole) == count
    rng = random.Random(name)
    chunked = Pd0Decoder()
    out: list[Message] = []
    pos = 0
    while pos < len(data):
        step = rng.randint(1, 700)
        out += chunked.feed(data[pos : pos + step], STAMP)
        pos += step
    out += chunked.flush(STAMP)
    assert out == whole
    assert chunked.stats == dec.stats


def test_sentinel_v_vendor_blocks_are_skipped_by_offset(shared_data: Path) -> None:
    dec, messages = decode_file(shared_data / "rdi_pd0" / "oce" / "adp_sentinel_v.pd0")
    ens = [m for m in messages if isinstance(m, Pd0Ensemble)]
    assert ens[0].other_block_ids[:4] == (0x0F01, 0x0A00, 0x0B00, 0x0C00)
    assert 0x7000 in ens[0].other_block_ids
    # The 1 MB cut ends inside an ensemble: counted, not raised.
    assert dec.stats.error_kinds == {"truncated ensemble": 1}


def test_explorer_bottom_track_is_vehicle_velocity_consistent_with_range(
    shared_data: Path,
) -> None:
    # A glider descending toward the sea floor: the bottom-track vertical velocity (earth
    # frame, vehicle over ground, up positive) integrates to the change of altitude.
    _, messages = decode_file(shared_data / "rdi_pd0" / "ooi_glider_explorer_dvl" / "LA100204.PD0")
    vel = [m for m in messages if isinstance(m, DvlVelocity)]
    assert len(vel) == 52
    good = [v for v in vel if v.valid and v.altitude_m is not None]
    assert len(good) >= 45
    assert all(v.frame is DvlFrame.EARTH for v in vel)
    predicted = 0.0
    for a, b in itertools.pairwise(good):
        assert a.device_ns is not None
        assert b.device_ns is not None
        assert a.velocity_mps is not None
        assert b.velocity_mps is not None
        dt = (b.device_ns - a.device_ns) / 1e9
        predicted += 0.5 * (a.velocity_mps[2] + b.velocity_mps[2]) * dt
    observed = good[-1].altitude_m - good[0].altitude_m  # type: ignore[operator]
    assert observed < -20.0  # it descended tens of metres
    assert predicted == pytest.approx(observed, rel=0.25)


def test_repository_bottom_track_capture_read_by_hand(test_data: Path) -> None:
    # Eight bottom-track ensembles of LA100204.PD0 (tests/data/pd0): each ensemble's
    # bottom-track block found by its offset and read at the RDI table's offsets here.
    data = (test_data / "pd0" / "good_bottom_track.pd0").read_bytes()
    dec, messages = decode_file(test_data / "pd0" / "good_bottom_track.pd0")
    velocities = [m for m in messages if isinstance(m, DvlVelocity)]
    assert len(velocities) == 8
    assert (dec.stats.frames, dec.stats.errors, dec.stats.resyncs) == (8, 0, 0)
    pos = 0
    for v in velocities:
        nbytes, _, ntypes = struct.unpack_from("<HBB", data, pos + 2)
        offsets = struct.unpack_from(f"<{ntypes}H", data, pos + 6)
        (bt,) = (pos + o for o in offsets if data[pos + o : pos + o + 2] == b"\x00\x06")
        raw_v = struct.unpack_from("<4h", data, bt + 24)
        raw_r = [lo + (hi << 16) for lo, hi in zip(
            struct.unpack_from("<4H", data, bt + 16), data[bt + 77 : bt + 81], strict=True
        )]  # fmt: skip
        assert v.frame is DvlFrame.EARTH  # EX bits 4-3 of these files
        assert v.beam_ranges_m == tuple(None if r == 0 else r / 100.0 for r in raw_r)
        if BAD_VELOCITY in raw_v[:3]:
            assert not v.valid
        else:
            # The bottom's velocity relative to the glider, negated: the glider's own.
            assert v.velocity_mps == tuple(-x / 1000.0 for x in raw_v[:3])
        pos += nbytes + 2
    assert pos == len(data)
    assert sum(v.valid for v in velocities) >= 6


def test_bad_bottom_track_beam_marks_three_beam_solution() -> None:
    ens = _synthetic_ensemble(bt_velocity=(100, -200, 50, BAD_VELOCITY))
    v = Pd0Decoder().feed(ens, STAMP)[1]
    assert isinstance(v, DvlVelocity)
    assert v.velocity_mps == (-0.1, 0.2, -0.05)
    assert v.three_beam_solution is True
    assert v.error_velocity_mps is None
    lost = Pd0Decoder().feed(_synthetic_ensemble(bt_velocity=(BAD_VELOCITY, 0, 0, 0)), STAMP)[1]
    assert isinstance(lost, DvlVelocity)
    assert not lost.valid
    assert lost.velocity_mps is None


def test_parse_pd0_rejects_bad_checksum_and_truncation() -> None:
    ens = _synthetic_ensemble(bt_velocity=(1, 2, 3, 4))
    assert parse_pd0(ens, STAMP).bottom_track is not None
    broken = bytearray(ens)
    broken[30] ^= 0xFF
    with pytest.raises(ParseError, match="checksum"):
        parse_pd0(bytes(broken), STAMP)
    with pytest.raises(ParseError, match="truncated"):
        parse_pd0(ens[:-3], STAMP)


def _synthetic_ensemble(*, bt_velocity: tuple[int, int, int, int]) -> bytes:
    """A minimal ensemble laid out from the RDI tables: fixed + variable leader + BT."""
    fixed = bytearray(59)
    fixed[8], fixed[9] = 4, 1  # beams, cells
    fixed[4], fixed[5] = 0b11001011, 0b01000001  # 600 kHz, 20 degrees, 4-beam janus
    fixed[25] = 0b00011111  # earth coordinates
    variable = bytearray(65)
    variable[0] = 0x80
    variable[4:11] = bytes([24, 5, 6, 7, 8, 9, 10])
    variable[14:16] = (1500).to_bytes(2, "little")
    bt = bytearray(85)
    bt[0] = 0x00
    bt[1] = 0x06
    for i, v in enumerate(bt_velocity):
        bt[24 + 2 * i : 26 + 2 * i] = v.to_bytes(2, "little", signed=True)
        bt[16 + 2 * i : 18 + 2 * i] = (1000 + i).to_bytes(2, "little")
    return encode_pd0([bytes(fixed), bytes(variable), bytes(bt)])


def test_encoders_write_back_what_the_parser_read() -> None:
    ens = parse_pd0(_synthetic_ensemble(bt_velocity=(100, -200, 50, BAD_VELOCITY)), STAMP)
    assert ens.bottom_track is not None
    fixed, variable = encode_fixed_leader(ens.fixed), encode_variable_leader(ens.variable)
    assert len(fixed) == 59  # the beam-angle byte was there
    assert len(variable) == 65  # and the Y2K clock
    bt = encode_bottom_track(ens.bottom_track, reference_layer_dm=(20, 40, 80), gain=1)
    assert len(bt) == 81
    again = parse_pd0(encode_pd0([fixed, variable, bt]), STAMP)
    assert again == ens
    # What the parser does not keep is where the RDI table puts it.
    assert struct.unpack_from("<3H", bt, 44) == (20, 40, 80)
    assert bt[76] == 1
    assert struct.unpack_from("<4h", bt, 50) == (BAD_VELOCITY,) * 4
    # A 24-bit range keeps its most significant byte at 77..80.
    big = dataclasses.replace(
        ens.bottom_track, range_cm=np.array([0x123456, 0, 1, 0xFFFFFF], dtype=np.uint32)
    )
    ranges = parse_pd0(encode_pd0([fixed, variable, encode_bottom_track(big)]), STAMP)
    assert ranges.bottom_track is not None
    assert ranges.bottom_track.range_cm.tolist() == [0x123456, 0, 1, 0xFFFFFF]


def test_encoders_refuse_what_the_format_cannot_hold() -> None:
    ens = parse_pd0(_synthetic_ensemble(bt_velocity=(1, 2, 3, 4)), STAMP)
    assert ens.bottom_track is not None
    with pytest.raises(ValueError, match="1 to 40"):
        encode_pd0([])
    with pytest.raises(ValueError, match="2-byte ID"):
        encode_pd0([b"\x00"])
    with pytest.raises(ValueError, match="24 bits"):
        encode_variable_leader(dataclasses.replace(ens.variable, ensemble_number=1 << 24))
    far = dataclasses.replace(ens.bottom_track, range_cm=np.array([1 << 24, 0, 0, 0]))
    with pytest.raises(ValueError, match="24-bit"):
        encode_bottom_track(far)
