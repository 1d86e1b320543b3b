"""Sensors unplugged and plugged back while the daemon runs, on real ptys behind udev-like
symlinks: the DVL's pty closes (the adapter pulled: its device node goes, the link
dangles) and a new one appears at the same path 1.2 s later; the gyrocompass's pty is
replaced at once (an adapter reset faster than the tick). The daemon says the DVL is lost
in ``/health``, keeps navigating on the others, reopens both ports by itself, and their data
flows again.

On main a sensor lost and back between two ticks was never seen: no close or open event
in the recording, no disconnection in ``/health``.
"""

from __future__ import annotations

import asyncio
import json
import random
from pathlib import Path
from typing import Any

from runtime_helpers import boat_config, run_on_emulators

from cslam_drivers.transport.capture import Capture
from cslam_drivers.transport.emulator import EmulatorOptions, PtyEmulator
from cslam_hil.recording import read_messages
from cslam_hil.recording.rawchunk import decode_raw
from cslam_hil.runtime.daemon import Daemon
from cslam_hil.sim import emulated_boat as eb

RUN_S = 4.6
GYRO_SWAP_S = 1.2  # the gyrocompass's pty replaced at once
DVL_OUT_S, DVL_BACK_S = 1.5, 2.7  # the DVL unplugged, plugged back


def _tail(stream: list[tuple[int, bytes]], from_s: float) -> list[tuple[int, bytes]]:
    """The part of a timed stream from ``from_s`` on, its times from 0 again."""
    t0 = int(from_s * 1e9)
    return [(t - t0, b) for t, b in stream if t >= t0]


def test_sensors_unplugged_and_plugged_back_are_reported_and_reopened(tmp_path: Path) -> None:
    track = eb.BoatTrack()
    gps = eb.gps_stream(track, RUN_S + 1, rng=random.Random(8))
    gyro = eb.heading_stream(track, RUN_S + 1)
    dvl = eb.dvl_stream(track, RUN_S + 1)
    links = {n: tmp_path / f"tty-{n}" for n in ("gyro", "dvl")}
    path = tmp_path / "unplug.mcap"

    def emulator(stream: list[tuple[int, bytes]], link: Path | None = None) -> PtyEmulator:
        return PtyEmulator(Capture.from_timed(stream), EmulatorOptions(), link_path=link)

    async def unplug_and_replug(daemon: Daemon, run: asyncio.Task[Any]) -> None:
        loop = asyncio.get_running_loop()
        t0 = loop.time()  # the sensors started playing
        await asyncio.sleep(GYRO_SWAP_S - (loop.time() - t0))
        await emus["gyro"].close()  # hung up, and a new pty behind the same link at once
        emus["gyro2"] = emulator(_tail(gyro, GYRO_SWAP_S), links["gyro"])
        await emus["gyro2"].start()
        players = [asyncio.create_task(emus["gyro2"].run())]
        await asyncio.sleep(DVL_OUT_S - (loop.time() - t0))
        await emus["dvl"].close()  # unplugged: the link dangles
        await asyncio.sleep(DVL_BACK_S - (loop.time() - t0))
        emus["dvl2"] = emulator(_tail(dvl, DVL_BACK_S), links["dvl"])
        await emus["dvl2"].start()  # plugged back
        players.append(asyncio.create_task(emus["dvl2"].run()))
        await run
        for p in players:
            p.cancel()
        await asyncio.gather(*players, return_exceptions=True)

    emus = {
        "gps": emulator(gps),
        "gyro": emulator(gyro, links["gyro"]),
        "dvl": emulator(dvl, links["dvl"]),
    }

    async def scenario() -> Daemon:
        for e in emus.values():
            await e.start()
        cfg = boat_config(tmp_path, {n: e.path for n, e in emus.items()})
        daemon = Daemon(cfg, mcap_path=path)
        await run_on_emulators(daemon, dict(emus), RUN_S, during=unplug_and_replug)
        for e in emus.values():  # the ones plugged in on the way too
            await e.close()
        return daemon

    daemon = asyncio.run(scenario())
    for name in ("gyro", "dvl"):
        stats = daemon.transports[name].stats
        assert (stats.disconnects, stats.reconnects) == (1, 1), (name, stats)
    messages, report = read_messages(path)
    assert report.complete

    def raw_events(sensor: str) -> list[tuple[str, int]]:
        return [
            (decode_raw(m.data)[0], m.log_time_ns) for m in messages if m.topic == f"/raw/{sensor}"
        ]

    # Each port closed once and opened again, and its data came after it reopened.
    for name in ("gyro", "dvl"):
        kinds = [k for k, _ in raw_events(name)]
        assert [k for k in kinds if k != "data"] == ["open", "close", "open"], name
        assert kinds[kinds.index("close") :].count("data") >= 8, name
    dvl_events = raw_events("dvl")
    closed_at = next(t for k, t in dvl_events if k == "close")
    opened_at = [t for k, t in dvl_events if k == "open"][-1]
    gap_s = (opened_at - closed_at) / 1e9
    # Lost for the time it was out (1.2 s), reopened within the reconnect backoff's longest
    # wait (0.8 s by then) of its coming back.
    assert DVL_BACK_S - DVL_OUT_S - 0.2 < gap_s < DVL_BACK_S - DVL_OUT_S + 1.0, gap_s

    # /health said so while it was out, and all is well again at the end.
    health = [(m.log_time_ns, json.loads(m.data)) for m in messages if m.topic == "/health"]
    during = [h for t, h in health if closed_at < t < opened_at]
    assert during
    for h in during:
        dvl_state = next(s for s in h["sensors"] if s["name"] == "dvl")
        assert dvl_state["state"] == "disconnected"
        assert h["degraded"]
        assert "dvl disconnected" in h["reason"]
    last = {s["name"]: s for s in health[-1][1]["sensors"]}
    assert all(s["state"] == "ok" for s in last.values()), last
    assert last["dvl"]["disconnects"] == 1
    assert last["gyro"]["disconnects"] == 1

    # Navigation went on without the DVL: the estimate at the pose rate (20 Hz) throughout.
    during_gap = [
        m for m in messages if m.topic == "/estimate" and closed_at < m.log_time_ns < opened_at
    ]
    assert len(during_gap) >= 0.8 * 20 * gap_s
