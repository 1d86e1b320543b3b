"""``cslam-hil run --config FILE`` as a process on emulated ptys, then ``cslam-hil replay``."""

from __future__ import annotations

import asyncio
import random
import sys
from pathlib import Path

from cslam_drivers.transport.capture import Capture
from cslam_drivers.transport.emulator import EmulatorOptions, PtyEmulator
from cslam_hil.cli.main import main
from cslam_hil.recording import read_messages
from cslam_hil.sim import emulated_boat as eb


def test_run_from_a_config_file_then_replay(tmp_path: Path) -> None:
    track = eb.BoatTrack()
    streams = {
        "gps": eb.gps_stream(track, 2.5, rng=random.Random(5)),
        "gyro": eb.heading_stream(track, 2.5),
        "dvl": eb.dvl_stream(track, 2.5),
    }
    mcap = tmp_path / "cli.mcap"

    async def scenario() -> int:
        emus = {
            n: PtyEmulator(Capture.from_timed(c), EmulatorOptions()) for n, c in streams.items()
        }
        for e in emus.values():
            await e.start()
        roles = {"gps": "gps", "gyro": "heading", "dvl": "velocity"}
        formats = {"gps": "nmea", "gyro": "nmea", "dvl": "waterlinked"}
        toml = ["vehicle_id = 3", 'name = "cli"']
        for n, e in emus.items():
            toml += [
                f"[sensors.{n}]",
                f'role = "{roles[n]}"',
                f'format = "{formats[n]}"',
                f'port = "{e.path}"',
            ]
        toml += ["[outputs.mcap]", f'directory = "{tmp_path}"']
        cfg = tmp_path / "boat.toml"
        cfg.write_text("\n".join(toml) + "\n")
        proc = await asyncio.create_subprocess_exec(
            sys.executable,
            "-m",
            "cslam_hil.cli.main",
            "run",
            "--config",
            str(cfg),
            "--mcap",
            str(mcap),
            "--duration",
            "4.0",
        )
        players = [asyncio.create_task(e.run()) for e in emus.values()]
        code = await proc.wait()
        await asyncio.gather(*players, return_exceptions=True)
        for e in emus.values():
            await e.close()
        return code

    assert asyncio.run(scenario()) == 0
    live, report = read_messages(mcap)
    assert report.complete
    live_est = [m.data for m in live if m.topic == "/estimate"]
    assert len(live_est) > 20
    out = tmp_path / "replayed.mcap"
    assert main(["replay", str(mcap), "--out", str(out)]) == 0
    replayed, _ = read_messages(out)
    assert [m.data for m in replayed if m.topic == "/estimate"] == live_est
