"""Helpers of the fault suite: a full file system for a child process, loopback ports."""

from __future__ import annotations

import random
import shutil
import socket
import subprocess
import sys
from pathlib import Path

from cslam_hil.sim import emulated_boat as eb


def namespaces_unavailable() -> str | None:
    """Why a tmpfs cannot be mounted in a private namespace here, or None."""
    if shutil.which("unshare") is None:
        return "no unshare(1)"
    probe = subprocess.run(
        ["unshare", "-rm", "sh", "-c", "mount -t tmpfs -o size=64k tmpfs /mnt"],
        capture_output=True,
        text=True,
        check=False,
    )
    if probe.returncode != 0:
        return f"cannot mount a tmpfs in a user namespace: {probe.stderr.strip()}"
    return None


def on_a_full_disk(
    mount: Path, size_kib: int, free_kib: int, trigger: Path | None, kept: Path, command: str
) -> list[str]:
    """``unshare`` arguments that run the shell ``command`` (a ``cslam-hil`` command line)
    with a tmpfs of ``size_kib`` mounted at ``mount``, all but ``free_kib`` taken by a
    ballast file. The ballast goes once ``trigger`` exists (never when it is None); at the
    end the ``.mcap`` files are copied to ``kept`` (the tmpfs goes with the namespace).
    SIGTERM to the process is passed on to the command, which stops cleanly."""
    script = "\n".join(
        [
            f"mount -t tmpfs -o size={size_kib}k tmpfs {mount} || exit 90",
            f"dd if=/dev/zero of={mount}/ballast bs=1k count={size_kib - free_kib} "
            "status=none || exit 91",
            f"(while [ ! -e {trigger} ]; do sleep 0.05; done; rm {mount}/ballast) "
            "</dev/null >/dev/null 2>&1 &"
            if trigger is not None
            else "true &",
            "waiter=$!",
            f"{sys.executable} -m cslam_hil.cli.main {command} &",
            "pid=$!",
            "trap 'kill -TERM $pid' TERM",
            "wait $pid",
            "code=$?",
            # A wait cut short by the trap: the command's own exit code comes now.
            "if [ $code -gt 128 ]; then wait $pid; code=$?; fi",
            "kill $waiter 2>/dev/null",
            f"cp {mount}/*.mcap {kept}/ 2>/dev/null",
            "exit $code",
        ]
    )
    return ["unshare", "-rm", "sh", "-c", script]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


_ROLES = {"gps": ("gps", "nmea"), "gyro": ("heading", "nmea"), "dvl": ("velocity", "waterlinked")}


def boat_toml(path: Path, ports: dict[str, str], vehicle: int, name: str, *sections: str) -> Path:
    """Write a boat configuration for ``cslam-hil run`` (a process) to ``path``: the sensors
    gps, gyro, dvl on ``ports``, then ``sections`` (TOML lines), and return ``path``."""
    toml = [f"vehicle_id = {vehicle}", f'name = "{name}"']
    for n, port in ports.items():
        role, fmt = _ROLES[n]
        toml += [f"[sensors.{n}]", f'role = "{role}"', f'format = "{fmt}"', f'port = "{port}"']
    path.write_text("\n".join([*toml, *sections]) + "\n")
    return path


def sensor_streams(
    duration_s: float, seed: int, track: eb.BoatTrack | None = None
) -> dict[str, list[tuple[int, bytes]]]:
    """The timed bytes of the boat's gps (noise seeded), gyro and dvl along ``track``."""
    track = track or eb.BoatTrack()
    return {
        "gps": eb.gps_stream(track, duration_s, rng=random.Random(seed)),
        "gyro": eb.heading_stream(track, duration_s),
        "dvl": eb.dvl_stream(track, duration_s),
    }
