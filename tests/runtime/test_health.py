"""Health with emulated faults: GPS outage, unplugged port, garbage, duplicates, reordering.

Nothing crashes, nothing received is lost from the recording, an outage degrades the
estimate (dead reckoning, growing covariance) and the returning GPS is taken back through
the gated update without a jump beyond the gate.
"""

from __future__ import annotations

import asyncio
import math
import random
from pathlib import Path

import numpy as np
from runtime_helpers import boat_config

from cslam_drivers.transport.capture import Capture
from cslam_drivers.transport.emulator import EmulatorOptions, PtyEmulator
from cslam_hil.core import chi_square_quantile
from cslam_hil.recording import read_messages
from cslam_hil.recording.estimate_record import estimate_document
from cslam_hil.recording.rawchunk import decode_raw
from cslam_hil.runtime.daemon import Daemon
from cslam_hil.sim import emulated_boat as eb

OUTAGE_S = (1.5, 3.6)
DURATION_S = 5.0


def _faulty_streams(track: eb.BoatTrack) -> dict[str, list[tuple[int, bytes]]]:
    rng = random.Random(9)
    gps = [
        (t, b)
        for t, b in eb.gps_stream(track, DURATION_S, rng=random.Random(2))
        if not OUTAGE_S[0] * 1e9 <= t < OUTAGE_S[1] * 1e9
    ]
    # After the outage: garbage between sentences, one epoch sent twice, two swapped.
    k = next(i for i, (t, _) in enumerate(gps) if t > 4.0e9)
    gps[k] = (gps[k][0], bytes(rng.randrange(256) for _ in range(40)) + gps[k][1])
    gps.insert(k + 2, (gps[k + 1][0] + 1_000_000, gps[k + 1][1]))  # duplicate
    a, b = gps[k + 4], gps[k + 5]
    gps[k + 4], gps[k + 5] = (a[0], b[1]), (b[0], a[1])  # epoch k+5 before k+4
    fog = eb.fog_stream(track, DURATION_S)
    for j in (500, 2500, 4200):  # line noise inside binary frames
        t, data = fog[j]
        fog[j] = (t, data[:10] + b"\x00\xff\x13" + data[10:])
    return {
        "gps": gps,
        "gyro": eb.heading_stream(track, DURATION_S),
        "fog": fog,
        "dvl": eb.dvl_stream(track, DURATION_S),
    }


async def _run(tmp_path: Path, streams: dict[str, list[tuple[int, bytes]]]) -> tuple[Daemon, Path]:
    emus = {
        n: PtyEmulator(Capture.from_timed(c), EmulatorOptions(rate=1.0)) for n, c in streams.items()
    }
    for e in emus.values():
        await e.start()
    cfg = boat_config(tmp_path, {n: e.path for n, e in emus.items()})
    path = tmp_path / "faults.mcap"
    daemon = Daemon(cfg, mcap_path=path)
    run = asyncio.create_task(daemon.run(DURATION_S + 0.9))
    await asyncio.sleep(0.3)  # the daemon opens its ports first (opening flushes input)
    players = [asyncio.create_task(e.run()) for e in emus.values()]
    await run
    await asyncio.gather(*players, return_exceptions=True)
    for e in emus.values():
        await e.close()
    return daemon, path


def test_gps_outage_garbage_duplicates_and_reordering(tmp_path: Path) -> None:
    track = eb.BoatTrack()
    streams = _faulty_streams(track)
    daemon, path = asyncio.run(_run(tmp_path, streams))
    messages, report = read_messages(path)
    assert report.complete

    # Nothing received is lost: the raw channels hold every byte the emulators sent.
    for name, chunks in streams.items():
        sent = b"".join(c for _, c in chunks)
        raw = b"".join(decode_raw(m.data)[3] for m in messages if m.topic == f"/raw/{name}")
        assert raw == sent, name

    est = [
        estimate_document(m.message_encoding, m.data) for m in messages if m.topic == "/estimate"
    ]
    t0 = est[0]["time_ns"]

    def at(t_s: float) -> dict[str, object]:
        return min(est, key=lambda e: abs((e["time_ns"] - t0) * 1e-9 - t_s))

    # Degraded during the outage (GPS timeout 1 s), not before, not at the end.
    assert not at(1.2)["degraded"]
    assert at(3.3)["degraded"]
    assert not at(4.8)["degraded"]
    logs = [m.decoded().message for m in messages if m.topic == "/log"]
    assert any("DEGRADED" in t and "gps" in t and "dead reckoning" in t for t in logs)
    assert any(t == "gps OK" for t in logs)

    # Dead reckoning: the position covariance grows through the outage, by the DVL velocity
    # noise integrated over it (the yaw uncertainty adds a little). The first sub-map is the
    # tangent plane itself, so its covariance is the global one: it starts from what the GPS
    # updates left, not from zero.
    def pos_var(e: dict[str, object]) -> float:
        c = np.array(e["covariance_local"]).reshape(3, 3)
        return float(np.trace(c[:2, :2]))

    start, end = at(OUTAGE_S[0] - 0.05), at(OUTAGE_S[1] - 0.05)
    opts = daemon.cfg.estimator
    dt = (end["time_ns"] - start["time_ns"]) * 1e-9
    expected = (opts.velocity_u_noise_density**2 + opts.velocity_v_noise_density**2) * dt
    assert 0.8 * expected <= pos_var(end) - pos_var(start) <= 1.5 * expected

    # Return: the first GPS update after the outage is accepted through the gate, and the
    # correction is no larger than the gate allows.
    gps_updates = [e for e in est if e["trigger"] == "gps"]
    back = next(e for e in gps_updates if (e["time_ns"] - t0) * 1e-9 > OUTAGE_S[1])
    i = est.index(back)
    before = est[i - 1]
    jump = math.hypot(
        back["pose_global"][0] - before["pose_global"][0],
        back["pose_global"][1] - before["pose_global"][1],
    )
    # |correction| <= sqrt(gate) * sqrt(largest prior eigenvalue): the Kalman step of an
    # innovation inside the chi-square gate.
    prior = np.array(before["covariance_pose"]).reshape(3, 3)[:2, :2]
    gate = chi_square_quantile(0.999, 2)
    assert jump <= math.sqrt(gate * np.linalg.eigvalsh(prior).max()) + 1e-9
    assert (
        math.hypot(*(np.array(back["pose_global"][:2]) - np.array(est[-1]["pose_global"][:2])))
        < 10.0
    )
    counts = daemon.core.estimator.counters.by_kind["gps"]
    assert counts.get("gated", 0) == 0
    assert counts["accepted"] >= 20

    # The faults were seen and counted: resyncs/parse errors on the FOG and GPS, the
    # duplicate and the swapped epoch refused by the estimator.
    health = [m.json() for m in messages if m.topic == "/health"][-1]
    by_name = {s["name"]: s for s in health["sensors"]}
    assert by_name["fog"]["resyncs"] + by_name["fog"]["parse_errors"] >= 3
    assert by_name["gps"]["resyncs"] + by_name["gps"]["parse_errors"] >= 1
    assert by_name["gps"]["timeouts"] == 1
    ignored = daemon.core.estimator.counters.by_kind["gps"].get("ignored", 0)
    assert ignored >= 2


def test_unplugged_and_replugged_gps_port(tmp_path: Path) -> None:
    """The GPS pty disappears (device unplugged) and comes back at the same udev-like path."""
    from cslam_hil.runtime.replay import replay

    track = eb.BoatTrack()
    gps = eb.gps_stream(track, 4.0, rng=random.Random(3))
    first = [(t, b) for t, b in gps if t < 1.5e9]
    second = [(t - 2.5e9, b) for t, b in gps if t >= 2.5e9]
    link = tmp_path / "gps0"

    async def scenario() -> Path:
        gps1 = PtyEmulator(Capture.from_timed(first), EmulatorOptions(rate=1.0), link_path=link)
        others = {
            "gyro": PtyEmulator(Capture.from_timed(eb.heading_stream(track, 4.0))),
            "dvl": PtyEmulator(Capture.from_timed(eb.dvl_stream(track, 4.0))),
        }
        await gps1.start()
        for e in others.values():
            await e.start()
        ports = {"gps": str(link), **{n: e.path for n, e in others.items()}}
        cfg = boat_config(tmp_path, ports)
        path = tmp_path / "unplug.mcap"
        daemon = Daemon(cfg, mcap_path=path)
        run = asyncio.create_task(daemon.run(4.6))
        await asyncio.sleep(0.3)
        players = [asyncio.create_task(e.run()) for e in [gps1, *others.values()]]
        await asyncio.sleep(1.6)
        await gps1.close()  # unplugged
        await asyncio.sleep(1.0)
        gps2 = PtyEmulator(Capture.from_timed(second), EmulatorOptions(rate=1.0), link_path=link)
        await gps2.start()  # plugged back: the link now points at a new pty
        players.append(asyncio.create_task(gps2.run()))
        await run
        await asyncio.gather(*players, return_exceptions=True)
        for e in [gps2, *others.values()]:
            await e.close()
        return path

    path = asyncio.run(scenario())
    messages, _ = read_messages(path)
    events = [decode_raw(m.data)[0] for m in messages if m.topic == "/raw/gps"]
    assert "close" in events
    assert events.index("close") < len(events) - 1 - events[::-1].index("open")
    logs = [m.decoded().message for m in messages if m.topic == "/log"]
    assert "gps disconnected" in logs
    assert any("DEGRADED" in t and "gps disconnected" in t for t in logs)
    assert logs.index("gps disconnected") < len(logs) - 1 - logs[::-1].index("gps OK")
    fixes_after = [
        m
        for m in messages
        if m.topic == "/gps/gps" and m.log_time_ns > messages[-1].log_time_ns - 1.5e9
    ]
    assert fixes_after  # data flows again after the re-plug
    # The connection events replay exactly too.
    out = tmp_path / "unplug_replayed.mcap"
    replay(path, out)
    replayed, _ = read_messages(out)
    assert [m.data for m in replayed if m.topic == "/estimate"] == [
        m.data for m in messages if m.topic == "/estimate"
    ]
