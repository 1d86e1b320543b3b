"""A simulated boat's sensors as byte streams: what each device sends, and when.

``sensor_streams`` encodes every reading of a :class:`~cslam_hil.sim.scenario.SimVehicle`
with the encoder of its device and returns, per sensor, the time-ordered list of
(emission time, bytes) plus the wire format and transport a real installation uses:

============  ===========  =========  ==========================================
sensor        device       format     transport
============  ===========  =========  ==========================================
``gps``       GNSS         nmea       serial (pty), GGA + RMC + GST each epoch
``compass``   gyrocompass  nmea       serial (pty), HDT + ROT
``dvl``       Explorer     pd0        serial (pty)
``fog``       KVH 1760     kvh        serial (pty)
``laser``     SICK LMS1xx  cola-b     TCP (the scanner is a TCP server, port 2111)
============  ===========  =========  ==========================================
"""

from __future__ import annotations

from dataclasses import dataclass

from cslam_hil.sim.encoders import (
    encode_cola_b_scan,
    encode_gps_epoch,
    encode_hdt,
    encode_kvh,
    encode_pd0,
    encode_rot,
)
from cslam_hil.sim.scenario import SimVehicle

__all__ = ["SensorStream", "sensor_streams"]


@dataclass(frozen=True)
class SensorStream:
    """One sensor's output: (emit time on the sim clock, bytes), time-ordered."""

    sensor: str
    format: str  # a cslam_drivers.formats name
    transport: str  # "pty" or "tcp"
    chunks: list[tuple[int, bytes]]

    @property
    def total_bytes(self) -> int:
        return sum(len(d) for _, d in self.chunks)


def sensor_streams(
    vehicle: SimVehicle, start_utc_ns: int, sensors: tuple[str, ...] | None = None
) -> list[SensorStream]:
    """Encode ``vehicle``'s readings; ``sensors`` limits which (default: all five)."""
    want = set(sensors) if sensors is not None else {"gps", "compass", "dvl", "fog", "laser"}
    out = []
    if "gps" in want:
        out.append(
            SensorStream(
                "gps",
                "nmea",
                "pty",
                [(g.emit_ns, encode_gps_epoch(g, start_utc_ns + g.t_ns)) for g in vehicle.gps],
            )
        )
    if "compass" in want:
        out.append(
            SensorStream(
                "compass",
                "nmea",
                "pty",
                [(h.emit_ns, encode_hdt(h) + encode_rot(h)) for h in vehicle.heading],
            )
        )
    if "dvl" in want:
        out.append(
            SensorStream(
                "dvl",
                "pd0",
                "pty",
                [(d.emit_ns, encode_pd0(d, start_utc_ns + d.t_ns)) for d in vehicle.dvl],
            )
        )
    if "fog" in want:
        out.append(
            SensorStream("fog", "kvh", "pty", [(f.emit_ns, encode_kvh(f)) for f in vehicle.fog])
        )
    if "laser" in want:
        out.append(
            SensorStream(
                "laser",
                "cola-b",
                "tcp",
                [(s.emit_ns, encode_cola_b_scan(s)) for s in vehicle.laser],
            )
        )
    for s in out:
        s.chunks.sort(key=lambda c: c[0])
    return out
