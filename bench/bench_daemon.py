"""Daemon cost with emulated sensors on real ptys (issue 7, item 8).

Sensors: DVL 10 Hz (Water Linked JSON), FOG 1000 Hz (KVH binary, delta angles), GPS 10 Hz
(NMEA GGA+GST) plus a 10 Hz gyrocompass (HDT), and a SICK LMS111 at 25 Hz (the real CoLa-B
telegrams of the shared capture, re-timed to 25 Hz). The emulators run in a separate process
so their CPU is not counted; the daemon runs in this process with MCAP recording on.

Printed: the daemon's CPU share of one core (process CPU time / wall time) against a
reference measured in the same run — a bare asyncio reader of the same ptys that does
nothing with the bytes (the I/O floor of any Python daemon) — and the latency from a
measurement's bytes being read (arrival stamp) to the updated estimate having left (after
the outputs' send, MAVLink to a UDP socket), per sensor that triggers an immediate
publication (GPS, heading, laser). Targets: <= 10 % of one core; latency <= 2 ms median,
<= 10 ms p99. Beside the CPU, the wake-ups a second of each loop (its thread's voluntary
context switches): every wake-up of a Python loop costs CPU whatever it then does, and
unlike a CPU share their count does not move with the machine's load.

With ``--live-client`` the daemon also serves the live view (``[outputs.live]``, Foxglove
WebSocket) and a client in another process subscribes to every channel it advertises and
decodes every message (protobuf views from their advertised schemas, JSON records), as
Foxglove on the shore would.

    .venv/bin/python bench/bench_daemon.py [--seconds 12] [--repeat 3] [--live-client]
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import math
import os
import random
import resource
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from cslam_drivers.transport.serial_port import SerialOptions, SerialStream
from cslam_hil.config import parse_config
from cslam_hil.runtime.daemon import Daemon

READ_INTERVAL_MS = 10.0  # FOG read every 10 ms: ~10 frames per read
SICK = (
    Path(__file__).resolve().parents[2]
    / "shared"
    / "data"
    / "sick_cola"
    / "20210302_lms111.pcapng.json"
)

_EMULATORS = r"""
import asyncio, pickle, sys
from pathlib import Path
from cslam_drivers.transport.capture import Capture
from cslam_drivers.transport.emulator import EmulatorOptions, PtyEmulator
streams = pickle.loads(Path(sys.argv[1]).read_bytes())
folder = Path(sys.argv[2])
async def main():
    opts = EmulatorOptions(rate=1.0, repeat=1)
    emus = [PtyEmulator(Capture.from_timed(c), opts, link_path=folder / n)
            for n, c in streams.items()]
    for e in emus:
        await e.start()
    (folder / "ready").write_text("1")
    while not (folder / "go").exists():
        await asyncio.sleep(0.01)
    await asyncio.gather(*(e.run() for e in emus), return_exceptions=True)
    for e in emus:
        await e.close()
asyncio.run(main())
"""


# The live view's client, in its own process (its CPU is not the daemon's): subscribes to
# every advertised channel and decodes every message as Foxglove would, from the advertised
# schema (protobuf for the Foxglove views, JSON for ours); prints its count when stopped.
_LIVE_CLIENT = r"""
import asyncio, base64, json, signal, struct, sys
import websockets
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory
factory = DecoderFactory()
def decoder(ch):
    if ch["encoding"] == "json":
        return json.loads
    schema = Schema(id=ch["id"], name=ch["schemaName"], encoding=ch["schemaEncoding"],
                    data=base64.b64decode(ch["schema"]))
    return factory.decoder_for(ch["encoding"], schema)
async def main(url):
    n = 0
    stop = asyncio.Event()
    asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, stop.set)
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"],
                                  max_size=None) as ws:
        subscribed, decoders = set(), {}
        async def read():
            nonlocal n
            async for raw in ws:
                if isinstance(raw, str):
                    op = json.loads(raw)
                    if op["op"] == "advertise":
                        subs = []
                        for ch in op["channels"]:
                            if ch["id"] not in subscribed:
                                subscribed.add(ch["id"])
                                sub = len(decoders)
                                decoders[sub] = decoder(ch)
                                subs.append({"id": sub, "channelId": ch["id"]})
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                elif raw[0] == 1:
                    (sub,) = struct.unpack_from("<I", raw, 1)
                    decoders[sub](raw[13:])
                    n += 1
        task = asyncio.create_task(read())
        await stop.wait()
        task.cancel()
    print(n, flush=True)
asyncio.run(main(sys.argv[1]))
"""


def _streams(seconds: float) -> dict[str, list[tuple[int, bytes]]]:
    from cslam_hil.sim import emulated_boat as eb

    # Moored: the SICK capture is of a static scene, so the boat must not move for its
    # features to be re-observed (a moving boat would make every scan's features new ones
    # and the map grow without bound, which is not what a boat at sea sees).
    track = eb.BoatTrack(speed_mps=0.0, yaw_rate_radps=0.0)
    out = {
        "gps": eb.gps_stream(track, seconds, rng=random.Random(1)),
        "gyro": eb.heading_stream(track, seconds),
        "fog": eb.fog_stream(track, seconds),
        "dvl": eb.dvl_stream(track, seconds),
    }
    if SICK.exists():
        from cslam_drivers.laser.sick import sick_capture_payloads

        scans = [p for _, p in sick_capture_payloads(SICK) if b"LMDscandata" in p[:30]]
        n = int(seconds * 25)
        out["sick"] = [(int(k * 40e6), scans[k % len(scans)]) for k in range(n)]
    return out


def _config(
    folder: Path, names: list[str], udp_port: int, mcap_dir: Path, live: bool = False
) -> object:
    roles = {
        "gps": ("gps", "nmea"),
        "gyro": ("heading", "nmea"),
        "fog": ("yaw_rate", "kvh"),
        "dvl": ("velocity", "waterlinked"),
        "sick": ("laser", "cola-b"),
    }
    sensors = {}
    for n in names:
        role, fmt = roles[n]
        s: dict[str, object] = {"role": role, "format": fmt, "port": str(folder / n)}
        if n == "fog":
            s["rate_hz"] = 1000.0
            s["read_interval_ms"] = READ_INTERVAL_MS
        sensors[n] = s
    return parse_config(
        {
            "vehicle_id": 1,
            "sensors": sensors,
            "outputs": {
                "pose_rate_hz": 20.0,
                "mcap": {"directory": str(mcap_dir)},
                "mavlink": {"enabled": True, "url": f"udpout:127.0.0.1:{udp_port}"},
                "live": {"enabled": live, "host": "127.0.0.1", "port": 0},
            },
            "submap": {"max_duration_s": 0.0, "max_distance_m": 0.0, "max_features": 0},
        }
    )


def _start_emulators(
    streams: dict[str, list[tuple[int, bytes]]], folder: Path
) -> subprocess.Popen[bytes]:
    import pickle

    blob = folder / "streams.pkl"
    blob.write_bytes(pickle.dumps(streams))
    proc = subprocess.Popen([sys.executable, "-c", _EMULATORS, str(blob), str(folder)])
    deadline = time.monotonic() + 30
    while not (folder / "ready").exists():
        if time.monotonic() > deadline or proc.poll() is not None:
            raise RuntimeError("emulators did not start")
        time.sleep(0.02)
    return proc


def _stop(proc: subprocess.Popen[bytes]) -> None:
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _wakeups() -> int:
    """Times the calling thread (the event loop's) has blocked and been woken so far."""
    return resource.getrusage(resource.RUSAGE_THREAD).ru_nvcsw


async def _bare_reader(folder: Path, names: list[str], seconds: float) -> tuple[float, int, float]:
    streams = {n: SerialStream(str(folder / n), SerialOptions()) for n in names}
    total = 0

    async def read(name: str, s: SerialStream) -> None:
        nonlocal total
        pause = READ_INTERVAL_MS / 1000 if name == "fog" else 0.0
        while True:
            if pause:
                await asyncio.sleep(pause)
            total += len(await s.read())

    tasks = [asyncio.create_task(read(n, s)) for n, s in streams.items()]
    await asyncio.sleep(0.2)
    (folder / "go").write_text("1")
    c0, w0, k0 = time.process_time(), time.monotonic(), _wakeups()
    await asyncio.sleep(seconds)
    wall = time.monotonic() - w0
    cpu = (time.process_time() - c0) / wall
    wakeups = (_wakeups() - k0) / wall
    for t in tasks:
        t.cancel()
    for s in streams.values():
        await s.close()
    await asyncio.gather(*tasks, return_exceptions=True)
    return cpu, total, wakeups


def _other_threads_cpu_s() -> float:
    """CPU seconds of this process's threads other than the main one (the live view's
    server threads; Linux /proc)."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0
    for task in Path("/proc/self/task").iterdir():
        if int(task.name) == os.getpid():
            continue
        try:
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue  # the thread ended
        total += int(fields[11]) + int(fields[12])  # utime, stime
    return total / tick


async def _daemon(
    folder: Path, names: list[str], seconds: float, mcap_dir: Path, live: bool
) -> tuple[float, float, Daemon, int, float]:
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    cfg = _config(folder, names, sink.getsockname()[1], mcap_dir, live)
    daemon = Daemon(cfg, mcap_path=mcap_dir / "bench.mcap", measure_latency=True)  # type: ignore[arg-type]
    client = None
    if daemon.live is not None:
        url = f"ws://127.0.0.1:{daemon.live.port}"
        client = subprocess.Popen(
            [sys.executable, "-c", _LIVE_CLIENT, url], stdout=subprocess.PIPE, text=True
        )
    run = asyncio.create_task(daemon.run(seconds + 0.5))
    await asyncio.sleep(0.2)
    (folder / "go").write_text("1")
    await asyncio.sleep(0.3)  # settle: ports open, first anchor
    c0, w0, t0, k0 = time.process_time(), time.monotonic(), _other_threads_cpu_s(), _wakeups()
    await asyncio.sleep(seconds - 0.6)
    wall = time.monotonic() - w0
    cpu = (time.process_time() - c0) / wall
    threads = (_other_threads_cpu_s() - t0) / wall
    wakeups = (_wakeups() - k0) / wall
    await run
    sink.close()
    received = 0
    if client is not None:
        client.terminate()
        out, _ = client.communicate(timeout=10)
        received = int(out.strip() or 0)
    return cpu, threads, daemon, received, wakeups


def core_replay_inputs(log: Path) -> tuple[Any, list[Any], float, socket.socket, Any]:
    """What feeding ``log``'s events to a fresh core takes (here and in core_parts.py): its
    recorded configuration, its events, their span in s, and a MAVLink output configuration
    sending to a local socket (returned: the caller closes it)."""
    from cslam_hil.runtime.replay import recorded_config, recorded_events

    cfg = recorded_config(log)
    events, _ = recorded_events(log)
    stamps = [m.log_time_ns for m in events]
    span_s = (max(stamps) - min(stamps)) / 1e9
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    mav_cfg = dataclasses.replace(
        cfg.outputs.mavlink, url=f"udpout:127.0.0.1:{sink.getsockname()[1]}"
    )
    return cfg, events, span_s, sink, mav_cfg


def _core_alone(log: Path, out: Path) -> tuple[float, float]:
    """CPU share of the fusion core alone: the recorded events of ``log`` fed in-process
    (cslam_hil.runtime.replay) to a fresh core recording to ``out`` and sending MAVLink
    to a local socket; best of 3. Returns (share of one core, span of the events in s)."""
    from cslam_hil.recording import McapRecorder
    from cslam_hil.runtime.mavlink_out import MavlinkOutput
    from cslam_hil.runtime.replay import feed_events
    from cslam_hil.runtime.wiring import build_core

    cfg, events, span_s, sink, mav_cfg = core_replay_inputs(log)
    best = math.inf
    for _ in range(3):
        rec = McapRecorder(out, metadata={})
        mav = MavlinkOutput(mav_cfg, cfg.vehicle_id)
        core = build_core(cfg, rec, [mav])
        c0 = time.process_time()
        feed_events(core, events)
        best = min(best, time.process_time() - c0)
        rec.close()
        mav.close()
    sink.close()
    return best / span_s, span_s


def _one_run(
    streams: dict[str, list[tuple[int, bytes]]],
    names: list[str],
    seconds: float,
    base: Path,
    live: bool,
) -> tuple[float, float, float, Daemon, int, int, tuple[float, float]]:
    """One reference run then one daemon run on fresh emulators: (ref CPU, daemon CPU, the
    CPU of its threads other than the loop's, the daemon, bytes the reference read,
    messages the live client decoded, the wake-ups a second of both loops)."""
    ref_dir, run_dir = base / "ref", base / "run"
    for d in (ref_dir, run_dir):
        shutil.rmtree(d, ignore_errors=True)
        d.mkdir()
    emu = _start_emulators(streams, ref_dir)
    ref_cpu, ref_bytes, ref_wakeups = asyncio.run(_bare_reader(ref_dir, names, seconds))
    _stop(emu)
    emu = _start_emulators(streams, run_dir)
    cpu, threads, daemon, received, wakeups = asyncio.run(
        _daemon(run_dir, names, seconds, base, live)
    )
    _stop(emu)
    return ref_cpu, cpu, threads, daemon, ref_bytes, received, (ref_wakeups, wakeups)


def main() -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--seconds", type=float, default=12.0)
    parser.add_argument(
        "--repeat",
        type=int,
        default=3,
        help="reference/daemon run pairs; the CPU verdict is on their median (a shared "
        "machine's load swings single runs by a point or more)",
    )
    parser.add_argument(
        "--keep-mcap", type=Path, default=None, help="copy the last daemon run's recording here"
    )
    parser.add_argument(
        "--live-client",
        action="store_true",
        help="serve the live view with a WebSocket client subscribed to every channel",
    )
    args = parser.parse_args()
    seconds = args.seconds
    streams = _streams(seconds + 1.0)
    names = list(streams)
    print(
        f"sensors: {', '.join(names)}  ({seconds:.0f} s at real time x {args.repeat}, ptys, "
        f"MCAP + MAVLink{' + live view with a client' if args.live_client else ''} on, "
        f"FOG read every {READ_INTERVAL_MS:.0f} ms by both); "
        f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs"
    )
    print(
        f"{'run':>4s}{'bare pty reader %':>20s}{'cslam-hil daemon %':>20s}{'ratio':>8s}"
        f"{'wake-ups/s':>16s}"
    )
    ref_cpus: list[float] = []
    cpus: list[float] = []
    lat: dict[str, list[int]] = {}
    worst_p99 = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp)
        for k in range(args.repeat):
            print(f"run {k + 1}/{args.repeat} ...", file=sys.stderr)
            ref_cpu, cpu, threads, daemon, ref_bytes, received, wakes = _one_run(
                streams, names, seconds, base, args.live_client
            )
            ref_cpus.append(ref_cpu)
            cpus.append(cpu)
            live_note = ""
            if args.live_client and daemon.live is not None:
                live_note = (
                    f"   live: {daemon.live.messages_logged} served, {received} decoded by "
                    f"the client; the server's threads {100 * threads:.1f} % of one core"
                )
            print(
                f"{k + 1:4d}{100 * ref_cpu:20.1f}{100 * cpu:20.1f}{cpu / max(ref_cpu, 1e-9):7.1f}x"
                f"{wakes[0]:8.0f} /{wakes[1]:6.0f}" + live_note
            )
            run_lat: list[int] = []
            for sensor, values in daemon.core.latencies_ns.items():
                lat.setdefault(sensor, []).extend(values)
                run_lat.extend(values)
            if run_lat:
                worst_p99 = max(worst_p99, float(np.percentile(np.array(run_lat) / 1e6, 99)))
        size = (base / "bench.mcap").stat().st_size
        core_cpu, span_s = _core_alone(base / "bench.mcap", base / "core.mcap")
        if args.keep_mcap is not None:
            shutil.copyfile(base / "bench.mcap", args.keep_mcap)
    med, med_ref = float(np.median(cpus)), float(np.median(ref_cpus))
    print(
        f"{'med':>4s}{100 * med_ref:20.1f}{100 * med:20.1f}{med / max(med_ref, 1e-9):7.1f}x"
        f"   daemon min {100 * min(cpus):.1f}, max {100 * max(cpus):.1f}"
    )
    print(
        f"target daemon <= 10 % of one core (median of runs): {'PASS' if med <= 0.10 else 'FAIL'}"
    )
    print(
        f"the core alone (the last run's {span_s:.0f} s of events replayed in-process through "
        f"a fresh core, MCAP and MAVLink on, best of 3): {100 * core_cpu:.1f} %; the rest "
        "is the event loop and the ports"
    )
    s = daemon.core.stats
    print(
        f"last run: messages {s.messages}, estimates {s.publishes}, MCAP {size / 1e6:.1f} MB, "
        f"late dropped {s.late_dropped}, ref bytes read {ref_bytes}"
    )
    print(f"{'latency (ms)':16s}{'n':>7s}{'median':>9s}{'p99':>9s}{'max':>9s}   (all runs)")
    all_lat: list[int] = []
    for sensor, values in sorted(lat.items()):
        a = np.array(values) / 1e6
        all_lat.extend(values)
        print(
            f"{sensor:16s}{a.size:7d}{np.median(a):9.3f}{np.percentile(a, 99):9.3f}{a.max():9.3f}"
        )
    if all_lat:
        a = np.array(all_lat) / 1e6
        med_lat, p99 = float(np.median(a)), float(np.percentile(a, 99))
        ok = med_lat <= 2.0 and p99 <= 10.0
        print(
            f"{'all':16s}{a.size:7d}{med_lat:9.3f}{p99:9.3f}{a.max():9.3f}   target median <= 2, "
            f"p99 <= 10: {'PASS' if ok else 'FAIL'} (worst run's p99 {worst_p99:.3f})"
        )
    print(
        "(DVL and FOG are inputs: their effect leaves with the next publication, "
        f"every {1000 / 20:.0f} ms at 20 Hz)"
    )
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
