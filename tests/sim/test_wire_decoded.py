"""Every simulated stream decoded by the real drivers' decoders gives back the readings.

This is the contract between the simulator and the drivers: the bytes the encoders write
are what the devices send, so the parsers recover the simulated values (to the wire's
resolution) with no errors and no resyncs.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cslam_drivers.fog.protocol import KvhConfig, KvhDecoder, KvhOutput
from cslam_drivers.formats import decoder_for
from cslam_drivers.framing import StreamDecoder
from cslam_hil.messages import (
    DvlFrame,
    DvlVelocity,
    GpsErrorEstimate,
    GpsFix,
    Heading,
    ImuSample,
    Stamp,
    YawRate,
)
from cslam_hil.sim import ScenarioOptions, build_scenario
from cslam_hil.sim.wire import sensor_streams


def _decoder(fmt: str) -> StreamDecoder:
    """The decoder of ``fmt``, set up as the simulated devices are (the boat configs say the
    same with ``output = "rate"`` in their decoder table): the DSP-1760 sends rates in radians."""
    if fmt == "kvh":
        return KvhDecoder(KvhConfig(output=KvhOutput.RATE, accelerometers=False))
    return decoder_for(fmt)


@pytest.fixture(scope="module")
def decoded():  # type: ignore[no-untyped-def]
    sc = build_scenario(ScenarioOptions(n_vehicles=1, duration_s=30.0, seed=11))
    v = sc.vehicles[0]
    out = {}
    for s in sensor_streams(v, sc.options.start_utc_ns, ("gps", "compass", "dvl", "fog")):
        dec = _decoder(s.format)
        msgs = []
        blob = b"".join(d for _, d in s.chunks)
        # Split the stream at arbitrary points, as reads from a pty do.
        rng = np.random.default_rng(0)
        cuts = np.sort(rng.integers(0, len(blob), size=len(blob) // 50))
        prev = 0
        for c in [*cuts.tolist(), len(blob)]:
            msgs += dec.feed(blob[prev:c], Stamp(0, 0))
            prev = c
        msgs += dec.flush(Stamp(0, 0))
        out[s.sensor] = (msgs, dec.stats)
    return sc, v, out


def test_nmea_gps_decodes_to_the_simulated_fixes(decoded) -> None:  # type: ignore[no-untyped-def]
    sc, v, out = decoded
    msgs, stats = out["gps"]
    assert stats.errors == 0
    assert stats.resyncs == 0
    ggas = [m for m in msgs if isinstance(m, GpsFix) and m.sentence == "GGA"]
    assert len(ggas) == len(v.gps)
    for m, g in zip(ggas, v.gps, strict=True):
        assert m.valid == g.fix
        if g.fix:
            assert m.lat_deg == pytest.approx(g.lat_deg, abs=1e-7)  # 1e-5 min = 1.7e-7 deg
            assert m.lon_deg == pytest.approx(g.lon_deg, abs=1e-7)
            assert m.std_east_m == pytest.approx(g.sigma_east_m, abs=0.006)
            e, n, _ = sc.ltp.to_enu(m.lat_deg, m.lon_deg, 0.0)
            assert math.hypot(e - g.east_m, n - g.north_m) < 0.03
    assert any(isinstance(m, GpsErrorEstimate) for m in msgs)


def test_compass_decodes_heading_and_rate(decoded) -> None:  # type: ignore[no-untyped-def]
    _, v, out = decoded
    msgs, stats = out["compass"]
    assert stats.errors == 0
    hdg = [m for m in msgs if isinstance(m, Heading)]
    rot = [m for m in msgs if isinstance(m, YawRate)]
    assert len(hdg) == len(rot) == len(v.heading)
    for m, h in zip(hdg, v.heading, strict=True):
        assert math.degrees(m.heading_rad) == pytest.approx(h.heading_true_deg, abs=0.006)
    for m, h in zip(rot, v.heading, strict=True):
        # ROT deg/min, bow to starboard positive -> rad/s counter-clockwise.
        want = -math.radians(h.rate_of_turn_deg_per_min) / 60.0
        assert m.yaw_rate_radps == pytest.approx(want, abs=math.radians(0.06) / 60)


def test_pd0_decodes_bottom_track(decoded) -> None:  # type: ignore[no-untyped-def]
    _, v, out = decoded
    msgs, stats = out["dvl"]
    assert stats.errors == 0
    vel = [m for m in msgs if isinstance(m, DvlVelocity)]
    assert len(vel) == len(v.dvl)
    for m, d in zip(vel, v.dvl, strict=True):
        assert m.frame is DvlFrame.SHIP
        assert m.valid == d.bottom_lock
        if d.bottom_lock:
            assert m.velocity_mps is not None
            # Ship axes (starboard, forward, up) of the vehicle's velocity.
            assert m.velocity_mps[1] == pytest.approx(d.velocity_mps[0], abs=6e-4)
            assert m.velocity_mps[0] == pytest.approx(-d.velocity_mps[1], abs=6e-4)
            assert m.three_beam_solution == d.three_beam
        assert m.ensemble_number == d.ensemble


def test_kvh_decodes_rates_and_counts_gaps(decoded) -> None:  # type: ignore[no-untyped-def]
    _, v, out = decoded
    msgs, stats = out["fog"]
    assert stats.errors == 0
    imu = [m for m in msgs if isinstance(m, ImuSample)]
    assert len(imu) == len(v.fog)
    for m, f in zip(imu, v.fog, strict=True):
        assert m.angular_rate_radps is not None
        assert m.angular_rate_radps[2] == pytest.approx(f.rate_radps[2], rel=1e-6, abs=1e-9)
        assert m.sequence == f.sequence
    # Frames dropped by the simulated link show up as sequence gaps.
    expected_missing = int(30.0 * 100 + 1) - len(v.fog)
    assert sum(m.missed_before for m in imu) == expected_missing
