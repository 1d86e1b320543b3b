"""Format names (as given to ``cslam-hil decode --format``) mapped to decoder factories.

Each factory takes no arguments and returns a fresh :class:`StreamDecoder`. Other modules
add their formats with :func:`register` (the MAVLink reader adds ``tlog``).
"""

from __future__ import annotations

from collections.abc import Callable

from cslam_drivers.framing import StreamDecoder

__all__ = ["DECODERS", "decoder_for", "register"]

DecoderFactory = Callable[[], StreamDecoder]

DECODERS: dict[str, DecoderFactory] = {}


def register(name: str, factory: DecoderFactory) -> None:
    """Make ``name`` decode with decoders made by ``factory``."""
    DECODERS[name] = factory


def decoder_for(name: str) -> StreamDecoder:
    """A fresh decoder for format ``name``; ValueError naming the known formats if unknown."""
    try:
        factory = DECODERS[name]
    except KeyError:
        known = ", ".join(sorted(DECODERS))
        raise ValueError(f"unknown format {name!r} (known: {known})") from None
    return factory()


def _register_builtin() -> None:
    from cslam_drivers.dvl.pd0 import Pd0Decoder
    from cslam_drivers.dvl.pd6 import Pd6Decoder
    from cslam_drivers.dvl.waterlinked import WaterLinkedDecoder
    from cslam_drivers.fog.protocol import KvhDecoder
    from cslam_drivers.gps.protocol import NmeaDecoder
    from cslam_drivers.laser.sick import ColaADecoder, ColaBDecoder
    from cslam_drivers.laser.velodyne import VelodyneDecoder

    register("nmea", NmeaDecoder)
    register("pd0", Pd0Decoder)
    register("pd6", Pd6Decoder)
    register("waterlinked", WaterLinkedDecoder)
    register("kvh", KvhDecoder)
    register("cola-a", ColaADecoder)
    register("cola-b", ColaBDecoder)
    register("velodyne", VelodyneDecoder)


_register_builtin()


def _register_mavlink() -> None:
    from cslam_drivers.mavlink.decoder import MavlinkDecoder

    register("tlog", MavlinkDecoder)  # a .tlog replays as the MAVLink stream it recorded
    register("mavlink", MavlinkDecoder)  # raw MAVLink bytes (serial capture, UDP dump)


_register_mavlink()
