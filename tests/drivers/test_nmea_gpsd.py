"""NMEA decoding of every gpsd regression log, against gpsd's own decoded output."""

from __future__ import annotations

from pathlib import Path

import pytest
from gpsd_oracle import compare_log, decode_log

# Only computes: runs in the parallel pass of make test (tests/conftest.py).
pytestmark = pytest.mark.cpu_bound


def _logs(shared: Path) -> list[Path]:
    return sorted((shared / "nmea_gpsd_logs").glob("*.log"))


def test_every_gpsd_log_agrees_with_gpsd(shared_data: Path) -> None:
    logs = _logs(shared_data)
    assert len(logs) >= 95
    totals: dict[str, int] = {}
    failures: list[str] = []
    decoded_any = set()
    for log in logs:
        result = compare_log(log)
        for key, n in result.compared.items():
            totals[key] = totals.get(key, 0) + n
        for key, details in result.mismatches.items():
            failures += [f"{log.name} {key}: {d}" for d in details[:3]]
        if sum(result.compared.values()):
            decoded_any.add(log.name)
    assert not failures, "\n".join(failures[:30])
    # Every field the issue names was compared many times (the numbers are what these
    # logs hold; they drop if decoding or matching silently stops).
    assert totals["time"] > 5000
    assert totals["lat"] > 4500
    assert totals["lon"] > 4500
    assert totals["altMSL"] > 400
    assert totals["speed"] > 800
    assert totals["track"] > 700
    assert totals["mode"] > 2000
    assert totals["heading"] >= 4
    assert totals["mheading"] >= 7
    assert totals["rot"] >= 7
    # Wherever gpsd reports a position or a heading, we compared one: no log passes by
    # decoding nothing. gpsd reports none for the AIS-only logs, the logs without checksums
    # and tn200*, whose receiver prints latitude 36000.0000; tnt-revolution.log has heading
    # only in the TNT compass's proprietary $PTNTHTM, which we do not decode.
    reporting = {log.name for log in logs if _gpsd_reports_position_or_heading(log)}
    assert reporting - decoded_any == {"tnt-revolution.log"}
    assert len(reporting) >= 85


def _gpsd_reports_position_or_heading(log: Path) -> bool:
    for line in Path(str(log) + ".chk").read_text(errors="replace").splitlines():
        if line.startswith('{"class":"TPV"') and '"lat":' in line:
            return True
        if line.startswith('{"class":"ATT"') and '"heading":' in line:
            return True
    return False


@pytest.mark.parametrize(
    ("name", "frames", "errors"),
    [
        ("hemi.log", 753, 0),
        ("bundg_zeus_9.log", 2334, 0),
        ("firefly-II.log", 46, 23),  # deliberately bad checksums
        ("hp58534a.log", 0, 13),  # no checksums at all
    ],
)
def test_frame_and_error_counts(shared_data: Path, name: str, frames: int, errors: int) -> None:
    dec, messages = decode_log(shared_data / "nmea_gpsd_logs" / name)
    assert (dec.stats.frames, dec.stats.errors) == (frames, errors)
    assert len(messages) >= frames


def test_nmea_fuzzy_cases_decode_without_escape(shared_data: Path) -> None:
    dec, messages = decode_log(shared_data / "nmea_gpsd_logs" / "nmea-fuzzy-cases.log")
    assert dec.stats.frames == 28
    assert messages


def test_repository_capture_agrees_with_gpsd(test_data: Path) -> None:
    # tests/data/nmea holds hemi.log and gpsd's output for it: the same comparison without
    # ../shared/data.
    log = test_data / "nmea" / "good.log"
    result = compare_log(log)
    assert not result.mismatches
    assert dict(result.compared) == {
        "mode": 215,
        "time": 343,
        "lat": 19,
        "lon": 19,
        "altMSL": 6,
        "speed": 6,
        "track": 6,
        "heading": 4,
    }
    dec, _ = decode_log(log)
    assert (dec.stats.frames, dec.stats.errors, dec.stats.resyncs) == (753, 0, 0)
