"""Reorder buffer: time order across sensors, bounded wait, stated late-data policy."""

from __future__ import annotations

import pytest

from cslam_hil.messages import Stamp
from cslam_hil.runtime.clock import ReplayClock, WallClock
from cslam_hil.runtime.reorder_buffer import ReorderBuffer, ReorderOptions

MS = 1_000_000


def test_fast_sensor_waits_for_a_slower_sensors_delay() -> None:
    # GPS data arrives up to 80 ms after its measurement time; the FOG's at once.
    buf: ReorderBuffer[str] = ReorderBuffer(
        {"fog": 0, "gps": 80 * MS}, ReorderOptions(max_wait_ns=200 * MS)
    )
    buf.push("fog", 100 * MS, 100 * MS, "fog100")
    assert buf.pop_ready(100 * MS) == []  # GPS could still deliver something older
    buf.push("gps", 40 * MS, 120 * MS, "gps40")  # measured at 40, arrived at 120
    out = buf.pop_ready(120 * MS)
    # The GPS watermark is now 40 (latest) vs 120-80 = 40: gps40 goes only when the FOG's
    # watermark (120) allows; fog100 needs GPS >= 100, i.e. now >= 180.
    assert [r.item for r in out] == ["gps40"]
    assert [r.item for r in buf.pop_ready(179 * MS)] == []
    assert [r.item for r in buf.pop_ready(180 * MS)] == ["fog100"]
    assert buf.stats.released_by_watermark == 2
    assert buf.stats.max_hold_ns == 80 * MS


def test_bounded_wait_releases_regardless_of_watermarks() -> None:
    buf: ReorderBuffer[int] = ReorderBuffer(
        {"a": 0, "b": 10_000 * MS}, ReorderOptions(max_wait_ns=50 * MS)
    )
    buf.push("a", 0, 0, 1)
    assert buf.pop_ready(49 * MS) == []
    assert [r.item for r in buf.pop_ready(50 * MS)] == [1]
    assert buf.stats.released_by_timeout == 1


def test_silent_sensor_does_not_hold_others() -> None:
    buf: ReorderBuffer[int] = ReorderBuffer({"a": 0, "b": 100 * MS})
    buf.set_live("b", False)
    buf.push("a", 5 * MS, 5 * MS, 1)
    assert [r.item for r in buf.pop_ready(5 * MS)] == [1]


def test_late_data_policy_clamps_within_tolerance_and_drops_beyond() -> None:
    buf: ReorderBuffer[str] = ReorderBuffer(
        {"a": 0, "b": 0}, ReorderOptions(late_tolerance_ns=20 * MS)
    )
    buf.push("a", 100 * MS, 100 * MS, "a100")
    assert [r.item for r in buf.pop_ready(100 * MS)] == ["a100"]
    late = buf.push("b", 90 * MS, 101 * MS, "b90")
    assert [(r.item, r.time_ns, r.late) for r in late] == [("b90", 100 * MS, True)]
    assert buf.push("b", 70 * MS, 102 * MS, "b70") == []
    assert buf.stats.late_clamped == 1
    assert buf.stats.late_dropped == 1
    assert buf.stats.late_by_sensor == {"b": 2}


def test_equal_times_keep_arrival_order_and_flush_empties() -> None:
    buf: ReorderBuffer[int] = ReorderBuffer({"a": 0, "b": 1000 * MS})
    for i in range(5):
        buf.push("a", 10 * MS, 10 * MS, i)
    assert [r.item for r in buf.flush()] == [0, 1, 2, 3, 4]
    assert len(buf) == 0


def test_misuse_raises() -> None:
    with pytest.raises(ValueError, match="unknown sensor"):
        ReorderBuffer({"a": 0}).push("z", 0, 0, 1)
    with pytest.raises(ValueError, match="max_delay_ns"):
        ReorderBuffer({"a": -1})
    with pytest.raises(ValueError, match="max_wait_ns"):
        ReorderBuffer({"a": 0}, ReorderOptions(max_wait_ns=-1))


def test_clocks() -> None:
    s = WallClock().now()
    assert s.host_mono_ns > 0
    assert s.host_utc_ns > 1_600_000_000 * 10**9
    c = ReplayClock()
    c.set(Stamp(5, 10))
    assert c.now() == Stamp(5, 10)
    assert c.monotonic_ns() == 5
    with pytest.raises(ValueError, match="cannot go back"):
        c.set(Stamp(4, 11))
