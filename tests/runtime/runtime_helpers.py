"""Helpers for daemon tests: emulated sensors on real ptys and a boat config for them."""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable, Iterable, Mapping
from pathlib import Path

from cslam_drivers.transport.emulator import PtyEmulator
from cslam_hil.config import parse_config
from cslam_hil.config.schema import BoatConfig
from cslam_hil.runtime.daemon import Daemon, DaemonResult


def boat_config(
    tmp_path: Path,
    ports: dict[str, str],
    extra: dict[str, object] | None = None,
    sensors_extra: dict[str, dict[str, object]] | None = None,
) -> BoatConfig:
    roles = {
        "gps": ("gps", "nmea"),
        "gyro": ("heading", "nmea"),
        "fog": ("yaw_rate", "kvh"),
        "dvl": ("velocity", "waterlinked"),
    }
    sensors: dict[str, dict[str, object]] = {}
    for name, port in ports.items():
        role, fmt = roles[name]
        s: dict[str, object] = {"role": role, "format": fmt, "port": port, "timeout_s": 1.0}
        if name == "fog":
            s["rate_hz"] = 1000.0
        s.update((sensors_extra or {}).get(name, {}))
        sensors[name] = s
    data: dict[str, object] = {
        "vehicle_id": 7,
        "name": "testboat",
        "sensors": sensors,
        "outputs": {"mcap": {"directory": str(tmp_path)}, "pose_rate_hz": 20.0},
        "submap": {"max_duration_s": 0.0, "max_distance_m": 0.0, "max_features": 0},
    }
    for k, v in (extra or {}).items():
        data[k] = v
    return parse_config(data)


def estimates(messages: Iterable[object]) -> list[bytes]:
    return [m.data for m in messages if getattr(m, "topic", "") == "/estimate"]  # type: ignore[attr-defined]


async def run_on_emulators(
    daemon: Daemon,
    emus: Mapping[str, PtyEmulator],
    run_s: float,
    during: Callable[[Daemon, asyncio.Task[DaemonResult]], Awaitable[None]] | None = None,
) -> None:
    """Run ``daemon`` for ``run_s`` while the (started) emulators play into its ports, then
    close them; ``during`` runs beside it once the sensors play (a client of its outputs)."""
    run = asyncio.create_task(daemon.run(run_s))
    await asyncio.sleep(0.3)  # the daemon opens its ports first (opening flushes input)
    players = [asyncio.create_task(e.run()) for e in emus.values()]
    if during is not None:
        await during(daemon, run)
    await run
    for p in players:
        p.cancel()
    await asyncio.gather(*players, return_exceptions=True)
    for e in emus.values():
        await e.close()
