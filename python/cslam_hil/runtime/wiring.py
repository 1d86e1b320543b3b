"""Where a boat configuration becomes its parts: one transport and one source per sensor.

The only place that turns a sensor's configuration into driver objects: the transport its
bytes arrive on and the source that decodes them (its decoder from the drivers' format
boundary, ``cslam_drivers.formats.decoder_for``, set up by the sensor's
``[sensors.NAME.decoder]`` table). The daemon, the replay and the desk rig build through
here and hand the parts to the core; nothing else in the runtime names a driver.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

from cslam_drivers.formats import decoder_for
from cslam_drivers.source import SensorSource
from cslam_drivers.transport.base import ByteStream
from cslam_drivers.transport.file import FileStream
from cslam_drivers.transport.gpsd import GPSD_PORT, GpsdStream
from cslam_drivers.transport.serial_port import SerialOptions, SerialStream
from cslam_drivers.transport.tcp import TcpClientStream
from cslam_drivers.transport.udp import UdpReceiver
from cslam_hil.config import BoatConfig, SensorConfig
from cslam_hil.recording import McapRecorder
from cslam_hil.runtime.boat_core import BoatCore, Output
from cslam_hil.runtime.clock import Clock

__all__ = ["build_core", "build_source", "build_sources", "build_transport"]


def build_transport(name: str, s: SensorConfig) -> ByteStream:
    """The transport of sensor ``name`` (not yet open)."""
    if s.transport == "serial":
        return SerialStream(s.port, SerialOptions(baudrate=s.baudrate), name=name)
    if s.transport == "tcp":
        return TcpClientStream(s.host, s.net_port, name=name)
    if s.transport == "udp":
        return UdpReceiver(s.host or "0.0.0.0", s.net_port, name=name)
    if s.transport == "gpsd":
        return GpsdStream(s.host or "127.0.0.1", s.net_port or GPSD_PORT, s.port, name=name)
    return FileStream(s.port, name=name)


def build_source(
    name: str, s: SensorConfig, transport: ByteStream | None, clock: Clock | None
) -> SensorSource:
    """Sensor ``name``'s source for the boat's core: its configured decoder, messages left
    unlabelled (the core carries the name beside them) and a high-rate IMU's reads as one
    columnar batch each."""
    return SensorSource(
        name, transport, decoder_for(s.format, s.decoder), clock, label=False, columnar=True
    )


def build_sources(
    cfg: BoatConfig,
    clock: Clock | None = None,
    transports: Mapping[str, ByteStream] | None = None,
) -> dict[str, SensorSource]:
    """Every configured sensor's source. ``transports``: the byte streams by sensor (None:
    no transport, the source only decodes: a replay)."""
    return {
        name: build_source(name, s, None if transports is None else transports[name], clock)
        for name, s in cfg.sensors.items()
    }


def build_core(
    cfg: BoatConfig,
    recorder: McapRecorder | None = None,
    outputs: Sequence[Output] = (),
    *,
    transports: Mapping[str, ByteStream] | None = None,
    clock: Clock | None = None,
    latency_clock: Callable[[], int] | None = None,
) -> BoatCore:
    """A boat core with the configured sources (on ``transports`` read with ``clock``;
    without transports, sources that only decode: a replay, a test feeding bytes)."""
    return BoatCore(cfg, build_sources(cfg, clock, transports), recorder, outputs, latency_clock)
