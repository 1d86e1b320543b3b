"""The boat core's typed events: link events (recorded and read back), late data counted
per sensor in /health, and the recorder as the only writer of the core's records."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cslam_hil.config import parse_config
from cslam_hil.messages import (
    CloseSubmapEvent,
    OriginEvent,
    Stamp,
    link_event_from_json,
    link_event_json,
)
from cslam_hil.recording import McapRecorder, read_messages
from cslam_hil.runtime.wiring import build_core
from cslam_hil.sim import emulated_boat as eb

_MS = 1_000_000
_UTC0 = 1_700_000_000_000_000_000


def test_link_events_round_trip_through_their_recorded_json() -> None:
    events = [
        CloseSubmapEvent(),
        CloseSubmapEvent(round=4),
        OriginEvent(3, (1.5, -2.25, 0.125), tuple(float(k) for k in range(9))),
        OriginEvent(3, (1.5, -2.25, 0.125), tuple(float(k) for k in range(9)), round=4),
    ]
    for e in events:
        obj = json.loads(json.dumps(link_event_json(e)))
        assert link_event_from_json(obj) == e
    # The recorded keys as before the events were typed (old logs replay the same).
    assert link_event_json(CloseSubmapEvent()) == {"kind": "close_submap"}
    assert list(link_event_json(events[3])) == ["kind", "submap", "origin", "covariance", "round"]
    with pytest.raises(ValueError, match="unknown link event kind"):
        link_event_from_json({"kind": "reboot"})
    with pytest.raises(ValueError, match="origin"):
        link_event_from_json({"kind": "origin", "submap": 1, "origin": [0.0], "covariance": []})


def _gga(hhmmss: str) -> bytes:
    return eb.nmea(f"GPGGA,{hhmmss},4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,")


def test_late_data_beyond_the_tolerance_is_counted_for_its_sensor_in_health(
    tmp_path: Path,
) -> None:
    # A receiver timed by its own clock sends an epoch 300 ms older than the one the filter
    # already has: too late to be used (tolerance 20 ms), dropped, and /health says so for
    # that sensor.
    cfg = parse_config(
        {
            "vehicle_id": 1,
            "frame": {"initial_yaw_deg": 10.0},
            "sensors": {
                "gps": {
                    "role": "gps",
                    "format": "nmea",
                    "port": "/dev/null",
                    "time_source": "device",
                },
                "dvl": {"role": "velocity", "format": "waterlinked", "port": "/dev/null"},
            },
        }
    )
    path = tmp_path / "late.mcap"
    rec = McapRecorder(path, metadata={})
    core = build_core(cfg, rec)
    t0 = 10_000 * _MS
    for k, (hhmmss, arrival) in enumerate(
        [("123519.00", t0), ("123520.00", t0 + 1000 * _MS), ("123519.70", t0 + 1010 * _MS)]
    ):
        core.on_data("gps", _gga(hhmmss), Stamp(arrival, _UTC0 + arrival))
        core.on_tick(Stamp(arrival + k, _UTC0 + arrival + k))
    core.finish(Stamp(t0 + 2000 * _MS, _UTC0 + t0 + 2000 * _MS))
    rec.close()
    assert core.reorder.stats.late_dropped == 1
    assert core.stats.late_dropped == 1
    assert core.health.sensors["gps"].late_dropped == 1
    assert core.health.sensors["dvl"].late_dropped == 0
    health = [json.loads(m.data) for m in read_messages(path, ["/health"])[0]]
    assert health
    sensors = {s["name"]: s for s in core.status(Stamp(t0, _UTC0))["sensors"]}  # type: ignore[union-attr]
    assert sensors["gps"]["late_dropped"] == 1
    assert sensors["dvl"]["late_dropped"] == 0


def test_a_core_needs_a_source_for_every_sensor() -> None:
    from cslam_hil.runtime.boat_core import BoatCore

    cfg = parse_config(
        {"vehicle_id": 1, "sensors": {"gps": {"role": "gps", "format": "nmea", "port": "x"}}}
    )
    with pytest.raises(ValueError, match="no source for sensors"):
        BoatCore(cfg, {})
