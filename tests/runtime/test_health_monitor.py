"""Health monitor states, transitions and the degraded reason, on hand-fed times."""

from __future__ import annotations

from cslam_drivers.framing import DecoderStats
from cslam_hil.runtime.health import HealthMonitor, SensorState

S = 1_000_000_000


def test_timeout_degrades_and_return_recovers() -> None:
    h = HealthMonitor({"gps": ("gps", 1 * S), "fog": ("yaw_rate", S // 5)})
    h.evaluate(0)
    for k in range(10):  # 10 Hz GPS, 100 Hz FOG for one second
        h.on_message("gps", k * S // 10)
    for k in range(100):
        h.on_message("fog", k * S // 100)
    changes = h.evaluate(S)
    assert {c.subject: c.new for c in changes} == {"gps": "ok", "fog": "ok"}
    assert not h.degraded
    assert abs(h.sensors["fog"].rate_hz(S) - 100.0) < 1.0
    for k in range(100, 300):
        h.on_message("fog", k * S // 100)
    changes = h.evaluate(3 * S)  # GPS silent for 2.1 s
    texts = [c.text for c in changes]
    assert "gps silent > 1.0 s" in texts
    assert h.degraded
    assert "gps silent 2.1 s: dead reckoning" in h.reason
    assert h.sensors["gps"].timeouts == 1
    h.on_message("gps", 3 * S + 1)
    changes = h.evaluate(3 * S + 2)
    assert [c.text for c in changes] == ["gps OK", "estimate OK: all sensors live"]
    assert h.sensors["gps"].state is SensorState.OK


def test_disconnect_and_decoder_counters() -> None:
    h = HealthMonitor({"dvl": ("velocity", S)})
    h.evaluate(0)
    h.on_message("dvl", 10)
    h.evaluate(20)
    h.on_disconnect("dvl", 30)
    changes = h.evaluate(40)
    assert changes[0].text == "dvl disconnected"
    assert changes[0].severity == 2
    assert "dvl disconnected: velocity lost" in h.reason
    stats = DecoderStats(errors=3, resyncs=2, skipped_bytes=17)
    h.on_decoder_stats("dvl", stats)
    snap = h.snapshot(50)
    assert snap["sensors"][0]["parse_errors"] == 3  # type: ignore[index]
    assert snap["sensors"][0]["disconnects"] == 1  # type: ignore[index]
    h.on_connect("dvl", 60)
    h.on_message("dvl", 70)
    assert next(c.new for c in h.evaluate(80)) == "ok"


def test_never_heard_sensor_times_out_from_start() -> None:
    h = HealthMonitor({"sick": ("laser", S)})
    assert h.evaluate(0) == []
    changes = h.evaluate(S + 1)
    assert changes[0].new == "silent"
    assert "sick never heard: no feature updates" in h.reason
