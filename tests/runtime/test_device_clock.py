"""Device clocks mapped onto the host clock (time_source = "device"), against known truth."""

from __future__ import annotations

import json
import random
from pathlib import Path

import numpy as np
import pytest

from cslam_hil.config import parse_config
from cslam_hil.messages import Stamp
from cslam_hil.recording import McapRecorder, read_messages
from cslam_hil.recording.estimate_record import estimate_document
from cslam_hil.runtime.boat_core import BoatCore
from cslam_hil.runtime.device_clock import DeviceClock
from cslam_hil.runtime.wiring import build_core
from cslam_hil.sim import emulated_boat as eb

# Only computes: runs in the parallel pass of make test (tests/conftest.py).
pytestmark = pytest.mark.cpu_bound

_MS = 1_000_000


def _delays(rng: random.Random, n: int) -> list[int]:
    # A serial receiver: 30 ms fixed plus an exponential jitter of 20 ms mean.
    return [30 * _MS + int(rng.expovariate(1 / 20.0) * _MS) for _ in range(n)]


def test_mapping_removes_the_delay_jitter_and_follows_drift() -> None:
    rng = random.Random(3)
    clock = DeviceClock(window_ns=30_000 * _MS, jump_ns=500 * _MS)
    n = 3000  # 5 minutes at 10 Hz
    truth = [1_000_000 * _MS + k * 100 * _MS for k in range(n)]  # host time of each epoch
    # The device's clock: 1234.5 s behind the host's and 20 ppm fast.
    device = [int((t - 1_234_500 * _MS) + (t - truth[0]) * 20e-6) for t in truth]
    arrival = [t + d for t, d in zip(truth, _delays(rng, n), strict=True)]
    mapped_err, arrival_err = [], []
    for k in range(n):
        m = clock.to_host(arrival[k], device[k])
        assert m is not None
        if k >= 100:  # once the window holds a fast message
            mapped_err.append((m - 30 * _MS - truth[k]) / _MS)
            arrival_err.append((arrival[k] - 30 * _MS - truth[k]) / _MS)
    mapped, arr = np.abs(mapped_err), np.abs(arrival_err)
    # Arrival minus latency: the jitter itself (20 ms mean). Mapped: the window's fastest
    # message's excess delay (about 20 ms / 300 messages) plus 20 ppm over 30 s (0.6 ms).
    assert np.mean(arr) > 15.0
    assert np.max(mapped) < 1.5
    assert np.mean(mapped) < 0.5
    assert clock.stats.mapped == n
    assert clock.stats.outliers == clock.stats.resets == 0


def test_a_stall_is_one_outlier_and_a_clock_jump_restarts_the_mapping() -> None:
    clock = DeviceClock(window_ns=10_000 * _MS, jump_ns=500 * _MS)
    t = [k * 100 * _MS for k in range(40)]
    for k in range(10):
        assert clock.to_host(t[k] + 30 * _MS, t[k]) == t[k] + 30 * _MS
    # One message held up 2 s by the host: timed by its arrival, the mapping unchanged.
    assert clock.to_host(t[10] + 2030 * _MS, t[10]) is None
    assert clock.to_host(t[11] + 30 * _MS, t[11]) == t[11] + 30 * _MS
    assert (clock.stats.outliers, clock.stats.resets) == (1, 0)
    # The device clock steps back 60 s (a receiver resetting its time): two messages by
    # arrival, the third restarts the mapping on the new scale.
    jumped = [tk - 60_000 * _MS for tk in t]
    assert clock.to_host(t[12] + 30 * _MS, jumped[12]) is None
    assert clock.to_host(t[13] + 30 * _MS, jumped[13]) is None
    assert clock.to_host(t[14] + 30 * _MS, jumped[14]) is None
    assert clock.stats.resets == 1
    assert clock.to_host(t[15] + 31 * _MS, jumped[15]) == t[15] + 30 * _MS
    with pytest.raises(ValueError, match="window_ns"):
        DeviceClock(window_ns=0, jump_ns=1)


def _core(time_source: str, rec: McapRecorder | None = None) -> BoatCore:
    cfg = parse_config(
        {
            "vehicle_id": 1,
            "frame": {"initial_yaw_deg": 17.0},
            "sensors": {
                "gps": {
                    "role": "gps",
                    "format": "nmea",
                    "port": "/dev/null",
                    "latency_ms": 30.0,
                    "max_delay_ms": 200.0,
                    "time_source": time_source,
                }
            },
        }
    )
    return build_core(cfg, rec)


def test_gnss_fixes_are_used_at_their_epoch(tmp_path: Path) -> None:
    """A receiver's NMEA through the fusion core: with time_source = "device" the filter
    takes each fix at its epoch (from the sentences' UTC time), not when it arrived."""
    track = eb.BoatTrack(speed_mps=2.0, yaw_rate_radps=0.02)
    stream = eb.gps_stream(track, 60.0, rng=random.Random(5))
    rng = random.Random(9)
    t0 = 5_000_000 * _MS  # host monotonic time of the first epoch
    epochs = [t0 + k * 100 * _MS for k in range(len(stream))]
    arrivals = [e + d for e, d in zip(epochs, _delays(rng, len(stream)), strict=True)]
    errors: dict[str, list[float]] = {}
    for source in ("arrival", "device"):
        path = tmp_path / f"{source}.mcap"
        rec = McapRecorder(path, metadata={})
        core = _core(source, rec)
        for k, (_, data) in enumerate(stream):
            core.on_data("gps", data, Stamp(arrivals[k], 1_700_000_000 * 10**9 + arrivals[k]))
            core.on_tick(Stamp(arrivals[k] + 50 * _MS, 0))
        rec.close()
        msgs, _ = read_messages(path, topics=["/estimate", "/health"])
        est = [
            estimate_document(m.message_encoding, m.data) for m in msgs if m.topic == "/estimate"
        ]
        times = sorted({e["time_ns"] for e in est if e["trigger"] == "gps"})
        assert len(times) > 500
        # Each used fix's time against the nearest epoch.
        ep = np.array(epochs)
        idx = np.clip(np.searchsorted(ep, times), 1, len(ep) - 1)
        nearest = np.minimum(np.abs(ep[idx] - times), np.abs(ep[idx - 1] - times))
        errors[source] = list(nearest[50:] / _MS)
        if source == "device":
            health = json.loads([m for m in msgs if m.topic == "/health"][-1].data)
            clock = health["device_clocks"]["gps"]
            assert clock["mapped"] > 1100  # the GGA and the GST of every epoch
            assert clock["resets"] == 0
    assert np.mean(errors["arrival"]) > 10.0
    assert np.max(errors["device"]) < 1.0
