"""Every daemon task is supervised: an exception nobody expected in a sensor's reader (here a
decoder that raises on one chunk) or in the tick is said with the task's name on the outputs
(STATUSTEXT, stderr), on ``/log`` and in ``/health``, and the task starts again, so the sensor
keeps delivering. On main the DVL's reader task died and the DVL was lost for the rest of the
run, reported only as "silent"."""

from __future__ import annotations

import asyncio
import json
import random
from pathlib import Path

import pytest
from runtime_helpers import boat_config, run_on_emulators

from cslam_drivers.framing import DecoderStats, StreamDecoder
from cslam_drivers.transport.capture import Capture
from cslam_drivers.transport.emulator import EmulatorOptions, PtyEmulator
from cslam_hil.messages import EstimateOut, Message, Stamp
from cslam_hil.recording import read_messages
from cslam_hil.runtime.daemon import Daemon
from cslam_hil.runtime.health import SensorState
from cslam_hil.sim import emulated_boat as eb

DURATION_S = 3.0
BOOM = b"BOOM\n"
pytestmark = pytest.mark.faults  # part of the fault suite (tests/faults/conftest.py)


class _Fragile:
    """A real decoder with one bug: a chunk holding ``BOOM`` raises out of ``feed``."""

    def __init__(self, inner: StreamDecoder) -> None:
        self.inner = inner
        self.stats: DecoderStats = inner.stats

    def feed(self, data: bytes, stamp: Stamp) -> list[Message]:
        if BOOM in data:
            raise RuntimeError("decoder bug")
        return self.inner.feed(data, stamp)

    def flush(self, stamp: Stamp) -> list[Message]:
        return self.inner.flush(stamp)


class _Statuses:
    """An output that keeps the status lines, and whose tick fails once."""

    def __init__(self, fail_tick: int) -> None:
        self.texts: list[str] = []
        self.ticks = 0
        self.fail_tick = fail_tick

    def publish(self, estimate: EstimateOut) -> None:
        pass

    def status(self, severity: int, text: str, host_mono_ns: int) -> None:
        self.texts.append(text)

    def tick(self, host_mono_ns: int, degraded: bool) -> None:
        self.ticks += 1
        if self.ticks == self.fail_tick:
            raise ValueError("output bug")


def test_a_reader_and_the_tick_that_raise_are_reported_and_restarted(tmp_path: Path) -> None:
    track = eb.BoatTrack()
    dvl = eb.dvl_stream(track, DURATION_S)
    half = len(dvl) // 3
    dvl.insert(half, (dvl[half][0], BOOM))
    streams = {
        "gps": eb.gps_stream(track, DURATION_S, rng=random.Random(4)),
        "gyro": eb.heading_stream(track, DURATION_S),
        "dvl": dvl,
    }
    statuses = _Statuses(fail_tick=50)

    async def scenario() -> Daemon:
        emus = {
            n: PtyEmulator(Capture.from_timed(c), EmulatorOptions()) for n, c in streams.items()
        }
        for e in emus.values():
            await e.start()
        cfg = boat_config(tmp_path, {n: e.path for n, e in emus.items()})
        daemon = Daemon(cfg, mcap_path=tmp_path / "run.mcap", outputs=[statuses])
        source = daemon.sources["dvl"]
        source.decoder = _Fragile(source.decoder)
        await run_on_emulators(daemon, emus, DURATION_S + 0.8)
        return daemon

    daemon = asyncio.run(scenario())
    core = daemon.core
    assert core.task_restarts == {"dvl": 1, "tick": 1}
    dvl_text = next(t for t in statuses.texts if t.startswith("dvl restarted"))
    assert dvl_text.startswith("dvl restarted: RuntimeError: decoder bug at test_supervision.py:")
    assert any(t.startswith("tick restarted: ValueError: output bug") for t in statuses.texts)
    # The DVL kept delivering after its reader's fault: nearly every report arrived, and it
    # never went silent (its timeout is 1 s; the restart takes 0.1 s).
    dvl_health = core.health.sensors["dvl"]
    assert dvl_health.messages >= len(dvl) - 1 - 3
    assert dvl_health.timeouts == 0
    assert dvl_health.state is SensorState.OK
    assert statuses.ticks > 50 + 20  # the tick went on too

    messages, report = read_messages(tmp_path / "run.mcap")
    assert report.complete
    logs = [m.decoded().message for m in messages if m.topic == "/log"]
    assert dvl_text in logs
    health = [json.loads(m.data) for m in messages if m.topic == "/health"]
    assert health[-1]["task_restarts"] == {"dvl": 1, "tick": 1}
