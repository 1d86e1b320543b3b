"""How each sensor format's decoder is set up: one typed options class per format.

A device's configuration that its bytes do not say (a KVH unit's =ROTFMT, a SICK's angle
origin) is given in a boat configuration's ``[sensors.NAME.decoder]`` table, whose keys
are the fields of the format's class here, and to ``cslam-hil decode`` as
``--decoder-option KEY=VALUE``. ``cslam_drivers.formats.decoder_for(format, options)``
builds the decoder from them.

They live with the messages because they are the contract between two layers that must
not know each other: the configuration validates and prints them (``config check``,
``config dump``) without loading any driver, and the drivers build decoders from them
without reading any configuration. Field docstrings are what ``config dump`` prints.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

__all__ = [
    "DECODER_OPTIONS",
    "DecoderOptions",
    "KvhOptions",
    "MavlinkOptions",
    "NoOptions",
    "Pd0Options",
    "Pd6Options",
    "SickOptions",
    "VelodyneOptions",
    "options_for",
]


@dataclass(frozen=True, slots=True)
class NoOptions:
    """The format has nothing to set up (NMEA, Water Linked JSON)."""


@dataclass(frozen=True, slots=True)
class KvhOptions:
    """KVH DSP-1750/1760 binary output: how the unit is configured (the frames do not say)."""

    output: Literal["delta_angle", "rate"] = "delta_angle"
    """What the rotation fields hold (=ROTFMT): delta angles or angular rates."""
    angle_unit: Literal["rad", "deg"] = "rad"
    """Unit of the rotation fields (=ROTUNITS)."""
    accelerometers: bool = True
    """The model has accelerometers (1750/1775 IMU); on a DSP-1760 the bytes are reserved."""
    temperature_hundredths: bool = False
    """Temperature in 1/100 degree (else whole degrees)."""
    fahrenheit: bool = False
    """Temperature reported in Fahrenheit."""


@dataclass(frozen=True, slots=True)
class Pd0Options:
    """Teledyne RDI PD0 ensembles."""

    velocities: bool = True
    """Also give a DvlVelocity for each ensemble with bottom track (else ensembles only)."""


@dataclass(frozen=True, slots=True)
class Pd6Options:
    """Teledyne RDI PD6 (ASCII) bursts."""

    prefer: tuple[Literal["ship", "instrument", "earth"], ...] = ("ship", "instrument", "earth")
    """Which of a burst's bottom-track velocities to give, first available in this order."""


@dataclass(frozen=True, slots=True)
class SickOptions:
    """SICK LMS1xx/5xx scans (CoLa-A and CoLa-B)."""

    angle_offset_deg: float = -90.0
    """Added to the scanner's angles to put 0 on its x axis (SICK counts from its side)."""


@dataclass(frozen=True, slots=True)
class VelodyneOptions:
    """Velodyne VLP-16 / HDL-32E data packets."""

    per_revolution: bool = True
    """One cloud per turn (the boat's laser features come from a turn's horizontal slice);
    false: one cloud per packet, a 5 degree wedge."""
    slice_scan: bool = False
    """Also give each cloud's horizontal slice as a LaserScan."""
    model: Literal["", "VLP-16", "HDL-32E"] = ""
    """The sensor model, when the packets' product byte is not to be trusted ("" = trust it)."""


@dataclass(frozen=True, slots=True)
class MavlinkOptions:
    """MAVLink streams (a telemetry log, raw bytes)."""

    dialect: str = "ardupilotmega"
    """pymavlink dialect module (pymavlink.dialects.v20.<dialect>)."""
    system_id: int = -1
    """Keep only messages from this system, 0..255 (-1: all)."""
    component_id: int = -1
    """And from this component, 0..255 (-1: all)."""


DecoderOptions = (
    NoOptions
    | KvhOptions
    | Pd0Options
    | Pd6Options
    | SickOptions
    | VelodyneOptions
    | MavlinkOptions
)

DECODER_OPTIONS: dict[str, type[DecoderOptions]] = {
    "nmea": NoOptions,
    "gpsd_json": NoOptions,
    "pd0": Pd0Options,
    "pd6": Pd6Options,
    "waterlinked": NoOptions,
    "kvh": KvhOptions,
    "cola-a": SickOptions,
    "cola-b": SickOptions,
    "velodyne": VelodyneOptions,
    "tlog": MavlinkOptions,
    "mavlink": MavlinkOptions,
}
"""Every format name (``cslam-hil decode --format``, a sensor's ``format``) -> its options."""


def options_for(name: str) -> type[DecoderOptions]:
    """The options class of format ``name``; ValueError naming the known formats."""
    try:
        return DECODER_OPTIONS[name]
    except KeyError:
        known = ", ".join(sorted(DECODER_OPTIONS))
        raise ValueError(f"unknown format {name!r} (known: {known})") from None
