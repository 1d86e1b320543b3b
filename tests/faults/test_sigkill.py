"""``cslam-hil run`` killed with SIGKILL at seeded random instants while its sensors (ptys)
keep talking, and started again on the same configuration each time: every killed
recording opens in the official ``mcap`` package's indexed reader once ``cslam-hil mcap
recover`` rewrote it, with at most the last second before the kill missing; the last run,
stopped cleanly, is complete and indexed as it is."""

from __future__ import annotations

import asyncio
import os
import random
import signal
import sys
import time
from pathlib import Path

from faults_helpers import boat_toml, sensor_streams
from mcap.reader import make_reader

from cslam_drivers.transport.capture import Capture
from cslam_drivers.transport.emulator import EmulatorOptions, PtyEmulator
from cslam_hil.cli.main import main
from cslam_hil.recording import read_messages

KILLS = 3
LAST_RUN_S = 1.5
STREAM_S = 40.0  # longer than the test: the sensors talk on whether anyone listens


def _official(path: Path) -> list[tuple[str, int]]:
    """(topic, log time) of every message, through the ``mcap`` package's indexed reader."""
    with path.open("rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        return [(c.topic, m.log_time) for _, c, m in reader.iter_messages()]


async def _started(mcap: Path, proc: asyncio.subprocess.Process) -> None:
    """Until the daemon's first flush of data reached the file, within a minute: the file
    starts with its header and metadata (the configuration, written through at once), and
    grows at the first flush of a chunk."""
    deadline = time.monotonic() + 60.0
    opened = 0
    while not opened or mcap.stat().st_size <= opened:
        assert proc.returncode is None, f"the daemon ended ({proc.returncode})"
        assert time.monotonic() < deadline, "the daemon never started recording"
        if not opened and mcap.exists():
            opened = mcap.stat().st_size
        await asyncio.sleep(0.01)


def test_sigkill_at_random_instants_loses_at_most_the_last_second(
    tmp_path: Path, fault_rng: random.Random
) -> None:
    streams = sensor_streams(STREAM_S, 9)
    killed: list[tuple[Path, int, float]] = []  # recording, UTC of the kill, after (s)

    async def scenario() -> int:
        emus = {
            n: PtyEmulator(Capture.from_timed(c), EmulatorOptions(), reader_timeout_s=None)
            for n, c in streams.items()
        }
        for e in emus.values():
            await e.start()
        cfg = boat_toml(
            tmp_path / "boat.toml",
            {n: e.path for n, e in emus.items()},
            4,
            "killed",
            "[outputs]\npose_rate_hz = 10.0",
            f'[outputs.mcap]\ndirectory = "{tmp_path}"',
        )
        players = [asyncio.create_task(e.run()) for e in emus.values()]

        async def daemon(mcap: Path, *extra: str) -> asyncio.subprocess.Process:
            return await asyncio.create_subprocess_exec(
                sys.executable,
                "-m",
                "cslam_hil.cli.main",
                "run",
                "--config",
                str(cfg),
                "--mcap",
                str(mcap),
                *extra,
                stderr=asyncio.subprocess.DEVNULL,
            )

        for k in range(KILLS):
            mcap = tmp_path / f"run{k}.mcap"
            proc = await daemon(mcap)
            await _started(mcap, proc)
            after = fault_rng.uniform(0.1, 1.2)
            await asyncio.sleep(after)
            killed.append((mcap, time.time_ns(), after))
            os.kill(proc.pid, signal.SIGKILL)
            assert await proc.wait() == -signal.SIGKILL
        # Started once more on the same configuration: it runs and stops cleanly.
        last = await daemon(tmp_path / "last.mcap", "--duration", str(LAST_RUN_S))
        code = await asyncio.wait_for(last.wait(), timeout=60.0)
        for p in players:
            p.cancel()
        await asyncio.gather(*players, return_exceptions=True)
        for e in emus.values():
            await e.close()
        return code

    code = asyncio.run(scenario())
    assert code == 0
    for mcap, kill_utc_ns, after in killed:
        what = f"{mcap.name} killed {after:.2f} s after its first flush"
        assert not read_messages(mcap)[1].complete, what  # no footer: a crashed file
        fixed = mcap.with_name(mcap.stem + ".recovered.mcap")
        assert main(["mcap", "recover", str(mcap), str(fixed)]) == 0, what
        got = _official(fixed)
        topics = {t for t, _ in got}
        assert {"/raw/gps", "/raw/gyro", "/raw/dvl", "/cslam/tick"} <= topics, what
        assert max(t for _, t in got) >= kill_utc_ns - 1_000_000_000, what
    got = _official(tmp_path / "last.mcap")  # closed cleanly: indexed as it is
    assert sum(t == "/estimate" for t, _ in got) > 5
    assert read_messages(tmp_path / "last.mcap")[1].complete
