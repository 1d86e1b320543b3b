"""Capture files with one damaged part (a pcap record header, a KVH text line, SICK JSON
entries of the wrong structure) or an unusual but valid form (the KVH rate variant, a tlog
counted from 1970): the loader steps over that part, says what it skipped
(``Capture.skipped``, and ``decode`` on stderr) and loads the rest. Each case used to lose
the whole file, or all of it after the damage, with exit code 0."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common

from cslam_drivers.captures import load_capture, pcap_udp_payloads, sick_capture_payloads
from cslam_drivers.fog.protocol import KvhDecoder
from cslam_drivers.laser.sick import encode_cola_b
from cslam_drivers.mavlink import TlogStats, iter_tlog
from cslam_drivers.transport.capture import SkippedPart
from cslam_hil.cli.main import main
from cslam_hil.messages import ImuSample, Stamp

DATA = Path(__file__).resolve().parents[1] / "data"
STAMP = Stamp(host_mono_ns=1, host_utc_ns=2)


def _record_offsets(pcap: bytes) -> list[int]:
    offsets, pos = [], 24
    while pos + 16 <= len(pcap):
        offsets.append(pos)
        pos += 16 + struct.unpack_from("<I", pcap, pos + 8)[0]
    return offsets


@pytest.mark.parametrize("damage", ["length", "time"])
def test_pcap_with_one_bad_record_header_keeps_every_other_packet(
    tmp_path: Path, damage: str
) -> None:
    good = (DATA / "velodyne" / "good.pcap").read_bytes()
    assert good[:4] == b"\xd4\xc3\xb2\xa1"  # little-endian microseconds
    whole = pcap_udp_payloads(DATA / "velodyne" / "good.pcap")
    offsets = _record_offsets(good)
    assert len(offsets) == len(whole) >= 6
    bad = bytearray(good)
    k = 2
    if damage == "length":
        struct.pack_into("<I", bad, offsets[k] + 8, 0x00FF_FFFF)  # incl_len: 16 MB
    else:
        struct.pack_into("<I", bad, offsets[k], 0x7FFF_0000)  # ts_sec: year 2038
    path = tmp_path / "bad.pcap"
    path.write_bytes(bytes(bad))
    skipped: list[SkippedPart] = []
    got = pcap_udp_payloads(path, skipped=skipped)
    assert [d.payload for d in got] == [d.payload for i, d in enumerate(whole) if i != k]
    record_bytes = offsets[k + 1] - offsets[k]
    assert skipped == [SkippedPart("bad pcap record header", 1, record_bytes)]
    assert load_capture("velodyne", path).skipped == tuple(skipped)


def test_pcap_cut_in_its_last_record_keeps_the_others(tmp_path: Path) -> None:
    good = (DATA / "velodyne" / "good.pcap").read_bytes()
    path = tmp_path / "cut.pcap"
    path.write_bytes(good[:-100])
    whole = pcap_udp_payloads(DATA / "velodyne" / "good.pcap")
    skipped: list[SkippedPart] = []
    got = pcap_udp_payloads(path, skipped=skipped)
    assert [d.payload for d in got] == [d.payload for d in whole[:-1]]
    assert [(s.reason, s.count) for s in skipped] == [("truncated last pcap record", 1)]


def _kvh_log(label: str, values: list[tuple[float, float, float]]) -> str:
    lines = []
    for i, (x, y, z) in enumerate(values):
        status = "unknown" if i == 0 else "0b1110111"
        lines.append(
            f" 1 {i + 2:8d} {i + 1:8d} {status:>10}   {label} (rad): {x:10.6f} {y:10.6f} "
            f"{z:10.6f}   angle (deg):   0.000000   0.000000   0.000000"
        )
    return "\n".join(lines) + "\n"


def _kvh_samples(path: Path) -> tuple[list[ImuSample], tuple[SkippedPart, ...]]:
    capture = load_capture("kvh", path)
    dec = KvhDecoder()
    out = [m for c in capture for m in dec.feed(c.data, STAMP)]
    assert dec.stats.errors == 0
    assert all(isinstance(m, ImuSample) for m in out)
    return out, capture.skipped  # type: ignore[return-value]


def test_kvh_text_log_with_one_bad_line_keeps_the_other_lines(tmp_path: Path) -> None:
    text = _kvh_log("delta", [(0.001 * i, -0.002, 0.0005) for i in range(40)]).splitlines()
    text.insert(17, " 1 garbage line from a serial console")
    path = tmp_path / "kvh.log"
    path.write_text("\n".join(text) + "\n")
    samples, skipped = _kvh_samples(path)
    assert len(samples) == 40
    assert [(s.reason, s.count) for s in skipped] == [("bad KVH text line", 1)]
    # The delta column is degrees (the script's label notwithstanding).
    assert samples[20].delta_angle_rad is not None
    assert samples[20].delta_angle_rad[0] == pytest.approx(math.radians(0.020), rel=1e-6)


def test_kvh_text_log_in_rate_mode_is_read_as_one_millisecond_per_line(tmp_path: Path) -> None:
    path = tmp_path / "kvh_rate.log"
    path.write_text(_kvh_log("rate", [(10.0, -20.0, 90.0)] * 30))
    samples, skipped = _kvh_samples(path)
    assert skipped == ()
    assert len(samples) == 30
    d = samples[5].delta_angle_rad
    assert d is not None
    # 90 deg/s over the 1 ms a line stands for.
    assert d[2] == pytest.approx(math.radians(0.090), rel=1e-6)
    assert d[0] == pytest.approx(math.radians(0.010), rel=1e-6)


def _heartbeats(n: int) -> list[bytes]:
    link = common.MAVLink(None, srcSystem=1, srcComponent=1)
    return [
        bytes(link.heartbeat_encode(common.MAV_TYPE_SUBMARINE, 3, 0, i, 0).pack(link))
        for i in range(n)
    ]


@pytest.mark.parametrize("little_endian", [False, True])
def test_tlog_counted_from_1970_is_read_whole(tmp_path: Path, little_endian: bool) -> None:
    # A companion computer without a real-time clock: times start at boot, in 1970.
    raw = _heartbeats(12)
    fmt = "<Q" if little_endian else ">Q"
    data = b"".join(struct.pack(fmt, 4_000_000 + 20_000 * i) + r for i, r in enumerate(raw))
    stats = TlogStats()
    records = list(iter_tlog(data, stats))
    assert [r.data for r in records] == raw
    assert [r.time_us for r in records] == [4_000_000 + 20_000 * i for i in range(12)]
    assert stats.resyncs == 0
    path = tmp_path / "boot.tlog"
    path.write_bytes(data)
    capture = load_capture("tlog", path)
    assert len(capture) == 12
    assert capture.skipped == ()


def test_tlog_whose_first_time_is_zero_loses_that_record_only(tmp_path: Path) -> None:
    raw = _heartbeats(10)
    t0 = 1_700_000_000_000_000
    times = [0] + [t0 + 20_000 * i for i in range(1, 10)]
    data = b"".join(struct.pack("<Q", t) + r for t, r in zip(times, raw, strict=True))
    path = tmp_path / "zero.tlog"
    path.write_bytes(data)
    capture = load_capture("tlog", path)
    assert [c.data for c in capture] == raw[1:]
    assert capture.skipped == (
        SkippedPart("bytes before the first tlog record", 1, 8 + len(raw[0])),
    )


def test_decode_reports_what_the_loader_skipped(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = _kvh_log("delta", [(0.001, 0.0, 0.0)] * 5) + "not a line\n"
    path = tmp_path / "kvh.log"
    path.write_text(text)
    assert main(["decode", "--format", "kvh", str(path)]) == 0
    captured = capsys.readouterr()
    assert len(captured.out.splitlines()) == 5
    assert "skipped 1 x bad KVH text line" in captured.err


def test_decode_of_a_capture_with_nothing_readable_fails(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "empty.json"
    path.write_text('[{"_source": {}}]')
    assert main(["decode", "--format", "cola-b", str(path)]) == 1
    assert "nothing readable" in capsys.readouterr().err


def _sick_entry(t: object, payload: bytes | str) -> dict[str, Any]:
    hex_text = payload.hex(":") if isinstance(payload, bytes) else payload
    tcp = {"tcp.payload": hex_text, "Timestamps": {"tcp.time_relative": t}}
    return {"_source": {"layers": {"tcp": tcp}}}


def test_sick_json_capture_with_wrong_entries_loads_the_rest(tmp_path: Path) -> None:
    good = [encode_cola_b(b"sSN LMDscandata " + bytes([i])) for i in range(3)]
    entries: list[Any] = [
        _sick_entry("0.0", good[0]),
        {"_source": {"layers": {}}},  # KeyError before
        {"_source": []},  # TypeError before
        _sick_entry(10**400, good[1]),  # OverflowError before
        _sick_entry("nan", good[1]),
        _sick_entry("0.5", "zz:qq"),  # not hex
        "not an object",
        _sick_entry("1.0", good[1]),
        _sick_entry("2.0", good[2]),
    ]
    text = json.dumps(entries)
    path = tmp_path / "capture.json"
    path.write_text(text)
    capture = load_capture("cola-b", path)
    assert [c.data for c in capture] == good
    assert [(s.reason, s.count) for s in capture.skipped] == [("bad capture entry", 6)]
    skipped: list[SkippedPart] = []
    assert len(sick_capture_payloads(path, skipped=skipped)) == 3
    assert tuple(skipped) == capture.skipped


@pytest.mark.parametrize(
    "text", ["{}", "[1, 2", "[" * 50_000 + "]" * 50_000, '{"_source": 1}', "\xff"]
)
def test_sick_json_capture_that_is_no_list_of_entries_is_a_clear_error(
    tmp_path: Path, text: str
) -> None:
    path = tmp_path / "capture.json"
    path.write_bytes(text.encode("latin-1"))
    with pytest.raises(ValueError, match=r"capture\.json"):
        load_capture("cola-b", path)
