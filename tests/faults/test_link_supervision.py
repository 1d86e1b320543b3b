"""The fleet link's tasks, the fusion node's loop and the daemon's reading of the autopilot
are supervised like the daemon's stream tasks (cslam_hil/supervision.py): an exception
nobody expected, in the link's poller, in a received datagram's handling, in a fusion round
or in handling the autopilot's bytes, is reported with the task's name (the daemon's
outputs, ``/log``, ``/health``; the node's status lines), and the work goes on.

On main the poller task died unseen (nothing was sent again: no heartbeat, no resend, no
ACK), a datagram's exception reached only asyncio's exception handler (a traceback on
stderr, nothing counted), and a fusion round's ended the node.
"""

from __future__ import annotations

import asyncio
import json
import socket
import time
from collections.abc import Callable
from pathlib import Path

from runtime_helpers import boat_config, run_on_emulators

from cslam_drivers.transport.capture import Capture
from cslam_drivers.transport.emulator import EmulatorOptions, PtyEmulator
from cslam_hil.config import LinkProtocolConfig
from cslam_hil.link.codec import CloseRequest
from cslam_hil.link.endpoint import LinkEndpoint, Received
from cslam_hil.link.udp import UdpLink
from cslam_hil.messages import EstimateOut
from cslam_hil.recording import McapRecorder, read_messages
from cslam_hil.runtime.clock import WallClock
from cslam_hil.runtime.daemon import Daemon
from cslam_hil.runtime.fusion_node import FusionNode, FusionNodeOptions
from cslam_hil.runtime.fusion_node_service import FusionNodeService
from cslam_hil.sim import emulated_boat as eb


def _fails_once(fn: Callable[..., object], at_call: int, exc: Exception) -> Callable[..., object]:
    """``fn``, except that its ``at_call``-th call raises ``exc`` (the bug under test)."""
    calls = 0

    def wrapped(*args: object) -> object:
        nonlocal calls
        calls += 1
        if calls == at_call:
            raise exc
        return fn(*args)

    return wrapped


def test_a_udp_link_reports_a_poller_and_a_receive_fault_and_goes_on() -> None:
    failures: list[tuple[str, str]] = []
    got: list[Received] = []

    async def scenario() -> tuple[UdpLink, UdpLink]:
        node = UdpLink(
            LinkEndpoint(250, 191),
            "udpin:127.0.0.1:0",
            got.append,
            time.monotonic_ns,
            time.time_ns,
            on_failure=lambda task, exc: failures.append((task, str(exc))),
        )
        # The owner's handling of a message raises once (a bug in the node's bookkeeping).
        node.on_message = _fails_once(got.append, 1, KeyError("owner bug"))  # type: ignore[assignment]
        await node.start()
        boat = UdpLink(
            LinkEndpoint(1, 191),
            f"udpout:127.0.0.1:{node.local_port}",
            lambda r: None,
            time.monotonic_ns,
            time.time_ns,
            on_failure=lambda task, exc: failures.append((task, str(exc))),
        )
        # The endpoint's poll (called by the poller only) raises once.
        ep = boat.endpoint
        ep.poll = _fails_once(ep.poll, 3, RuntimeError("poll bug"))  # type: ignore[method-assign]
        await boat.start()
        for k in range(3):
            boat.send(250, CloseRequest(k + 1, k))
            await asyncio.sleep(0.3)  # past the poller's first restart pause (0.1 s)
        await boat.close()
        await node.close()
        return node, boat

    node, boat = asyncio.run(scenario())
    assert sorted(failures) == [("link-poll", "poll bug"), ("link-receive", "'owner bug'")]
    assert (boat.stats.task_failures, node.stats.task_failures) == (1, 1)
    assert dict(boat.supervisor.restarts) == {"link-poll": 1}
    # The first request was lost to the owner's bug; the link carried the others.
    assert [r.message for r in got] == [CloseRequest(2, 1), CloseRequest(3, 2)]


class _Statuses:
    def __init__(self) -> None:
        self.texts: list[str] = []

    def publish(self, estimate: EstimateOut) -> None:
        pass

    def status(self, severity: int, text: str, host_mono_ns: int) -> None:
        self.texts.append(text)

    def tick(self, host_mono_ns: int, degraded: bool) -> None:
        pass


def test_the_daemon_reports_its_link_poller_fault_and_the_link_goes_on(tmp_path: Path) -> None:
    track = eb.BoatTrack()
    statuses = _Statuses()
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    listener.setblocking(False)
    heard: list[float] = []

    async def listen(daemon: Daemon, run: object) -> None:
        assert daemon.link is not None
        ep = daemon.link.udp.endpoint
        ep.poll = _fails_once(ep.poll, 5, RuntimeError("link bug"))  # type: ignore[method-assign]
        loop = asyncio.get_running_loop()
        end = loop.time() + 2.0
        while loop.time() < end:
            try:
                listener.recv(4096)
                heard.append(loop.time())
            except BlockingIOError:
                await asyncio.sleep(0.01)

    async def scenario() -> Daemon:
        emu = PtyEmulator(Capture.from_timed(eb.gps_stream(track, 3.0)), EmulatorOptions())
        await emu.start()
        port = listener.getsockname()[1]
        cfg = boat_config(
            tmp_path,
            {"gps": emu.path},
            {
                "link": {
                    "enabled": True,
                    "url": f"udpout:127.0.0.1:{port}",
                    "require_signing": False,
                    "heartbeat_hz": 10.0,
                }
            },
        )
        daemon = Daemon(cfg, mcap_path=tmp_path / "run.mcap", outputs=[statuses])
        await run_on_emulators(daemon, {"gps": emu}, 2.6, during=listen)
        return daemon

    daemon = asyncio.run(scenario())
    listener.close()
    assert daemon.core.task_restarts == {"link-poll": 1}
    text = next(t for t in statuses.texts if t.startswith("link-poll restarted"))
    assert text.startswith("link-poll restarted: RuntimeError: link bug at test_link_supervision")
    # Heartbeats (10 Hz) went on after the fault: the poller ran again.
    assert len(heard) >= 12
    assert heard[-1] - heard[0] > 1.5
    messages, _ = read_messages(tmp_path / "run.mcap")
    logs = [json.loads(m.data)["message"] for m in messages if m.topic == "/log"]
    assert text in logs
    health = [json.loads(m.data) for m in messages if m.topic == "/health"]
    assert health[-1]["task_restarts"] == {"link-poll": 1}
    assert health[-1]["link"]["udp"]["task_failures"] == 1


def test_a_fusion_round_that_raises_is_reported_and_the_node_fuses_on(tmp_path: Path) -> None:
    lines: list[str] = []
    recorder = McapRecorder(tmp_path / "node.mcap", keep_going=True)
    node = FusionNode({}, FusionNodeOptions(period_s=0.2, first_s=0.2), recorder)
    service = FusionNodeService(
        node,
        250,
        LinkProtocolConfig(url="udpin:127.0.0.1:0", require_signing=False),
        WallClock(),
        collect_timeout_s=0.1,
        vehicles={"boat1": 1},
        status=lines.append,
        name="shore",
    )
    service.fusion_round = _fails_once(  # type: ignore[method-assign]
        service.fusion_round, 2, ValueError("fusion bug")
    )

    async def scenario() -> None:
        await service.start()
        await service.run(asyncio.Event(), 1.5)
        service.record_health(force=True)
        await service.close()

    asyncio.run(scenario())
    recorder.close()
    assert service.task_restarts == {"fusion": 1}
    assert len(lines) == 1
    assert lines[0].startswith("fusion restarted: ValueError: fusion bug at test_link_supervision")
    assert service.stats.rounds >= 4  # the schedule went on after the faulty round
    messages, report = read_messages(tmp_path / "node.mcap")
    assert report.complete
    logs = [json.loads(m.data) for m in messages if m.topic == "/log"]
    assert [(m["message"], m["name"]) for m in logs] == [(lines[0], "shore")]
    assert [json.loads(m.data) for m in messages if m.topic == "/health"][-1]["task_restarts"] == {
        "fusion": 1
    }


def test_a_fault_in_handling_the_autopilots_bytes_is_reported(tmp_path: Path) -> None:
    """The autopilot's side of the MAVLink output (TIMESYNC requests) is read in a reader
    callback; an exception there is reported as "autopilot-receive" and the next bytes are
    handled (on main it reached only asyncio's exception handler)."""
    track = eb.BoatTrack()
    statuses = _Statuses()
    autopilot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    autopilot.bind(("127.0.0.1", 0))
    handled: list[bytes] = []

    async def talk(daemon: Daemon, run: object) -> None:
        out = daemon._mavlink
        assert out is not None
        assert out._sock is not None
        session = out.session

        def on_bytes(data: bytes, now_ns: int) -> None:
            handled.append(data)
            session.__class__.on_bytes(session, data, now_ns)

        session.on_bytes = _fails_once(on_bytes, 1, RuntimeError("autopilot bug"))  # type: ignore[method-assign]
        port = out._sock.getsockname()[1]
        for k in range(3):
            autopilot.sendto(b"\xfd\x00junk%d" % k, ("127.0.0.1", port))
            await asyncio.sleep(0.2)

    async def scenario() -> Daemon:
        emu = PtyEmulator(Capture.from_timed(eb.gps_stream(track, 2.0)), EmulatorOptions())
        await emu.start()
        cfg = boat_config(
            tmp_path,
            {"gps": emu.path},
            {
                "outputs": {
                    "mcap": {"directory": str(tmp_path)},
                    "mavlink": {
                        "enabled": True,
                        "url": f"udpout:127.0.0.1:{autopilot.getsockname()[1]}",
                    },
                }
            },
        )
        daemon = Daemon(cfg, mcap_path=tmp_path / "run.mcap", outputs=[statuses])
        await run_on_emulators(daemon, {"gps": emu}, 1.2, during=talk)
        return daemon

    daemon = asyncio.run(scenario())
    autopilot.close()
    assert daemon.core.task_restarts == {"autopilot-receive": 1}
    assert any(t.startswith("autopilot-receive restarted: RuntimeError") for t in statuses.texts)
    assert len(handled) == 2  # the two datagrams after the fault were handled
