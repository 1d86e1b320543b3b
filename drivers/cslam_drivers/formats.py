"""The driver boundary: a format name and its typed options -> a fresh decoder.

Every format (``cslam-hil decode --format``, a sensor's ``format``) has an options class
in :mod:`cslam_hil.messages.decoder_options` (filled from the sensor's
``[sensors.NAME.decoder]`` table or ``decode --decoder-option``) and a builder here.
Everything outside the drivers gets its decoders from :func:`decoder_for`, and no module
outside them names a format's classes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, Literal, get_args, get_origin, get_type_hints

from cslam_drivers.framing import StreamDecoder
from cslam_hil.messages.decoder_options import (
    DECODER_OPTIONS,
    DecoderOptions,
    KvhOptions,
    MavlinkOptions,
    NoOptions,
    Pd0Options,
    Pd6Options,
    SickOptions,
    VelodyneOptions,
    options_for,
)

__all__ = ["DECODERS", "decoder_for", "parse_options"]


def _nmea(_: NoOptions) -> StreamDecoder:
    from cslam_drivers.gps.protocol import NmeaDecoder

    return NmeaDecoder()


def _gpsd_json(_: NoOptions) -> StreamDecoder:
    from cslam_drivers.gps.gpsd_json import GpsdJsonDecoder

    return GpsdJsonDecoder()


def _waterlinked(_: NoOptions) -> StreamDecoder:
    from cslam_drivers.dvl.waterlinked import WaterLinkedDecoder

    return WaterLinkedDecoder()


def _pd0(o: Pd0Options) -> StreamDecoder:
    from cslam_drivers.dvl.pd0 import Pd0Decoder

    return Pd0Decoder(velocities=o.velocities)


def _pd6(o: Pd6Options) -> StreamDecoder:
    from cslam_drivers.dvl.pd6 import Pd6Decoder
    from cslam_hil.messages import DvlFrame

    return Pd6Decoder(prefer=tuple(DvlFrame(f) for f in o.prefer))


def _kvh(o: KvhOptions) -> StreamDecoder:
    from cslam_drivers.fog.protocol import AngleUnit, KvhConfig, KvhDecoder, KvhOutput

    output = KvhOutput.RATE if o.output == "rate" else KvhOutput.DELTA_ANGLE
    return KvhDecoder(
        KvhConfig(
            output=output,
            angle_unit=AngleUnit(o.angle_unit),
            accelerometers=o.accelerometers,
            temperature_hundredths=o.temperature_hundredths,
            fahrenheit=o.fahrenheit,
        )
    )


def _cola(binary: bool) -> Callable[[SickOptions], StreamDecoder]:
    def build(o: SickOptions) -> StreamDecoder:
        from cslam_drivers.laser.sick import ColaADecoder, ColaBDecoder

        cls = ColaBDecoder if binary else ColaADecoder
        return cls(angle_offset_deg=o.angle_offset_deg)

    return build


def _velodyne(o: VelodyneOptions) -> StreamDecoder:
    from cslam_drivers.laser.velodyne import VelodyneDecoder

    return VelodyneDecoder(
        per_revolution=o.per_revolution, slice_scan=o.slice_scan, model=o.model or None
    )


def _mavlink(o: MavlinkOptions) -> StreamDecoder:
    from cslam_drivers.mavlink.decoder import MavlinkDecoder
    from cslam_drivers.mavlink.decoder import MavlinkOptions as Options

    return MavlinkDecoder(
        Options(
            dialect=o.dialect,
            system_id=None if o.system_id < 0 else o.system_id,
            component_id=None if o.component_id < 0 else o.component_id,
        )
    )


# Format name -> builder from its options (the classes are imported when first built, so
# naming a format loads only its driver).
DECODERS: dict[str, Callable[[Any], StreamDecoder]] = {
    "nmea": _nmea,
    "gpsd_json": _gpsd_json,  # gpsd's JSON reports (transport = "gpsd", or a capture of them)
    "pd0": _pd0,
    "pd6": _pd6,
    "waterlinked": _waterlinked,
    "kvh": _kvh,
    "cola-a": _cola(binary=False),
    "cola-b": _cola(binary=True),
    "velodyne": _velodyne,
    "tlog": _mavlink,  # a .tlog replays as the MAVLink stream it recorded
    "mavlink": _mavlink,  # raw MAVLink bytes (serial capture, UDP dump)
}
assert set(DECODERS) == set(DECODER_OPTIONS), "every format needs options and a builder"


def decoder_for(name: str, options: DecoderOptions | None = None) -> StreamDecoder:
    """A fresh decoder for format ``name`` set up by ``options`` (the format's options
    class; None: its defaults). ValueError naming the known formats if ``name`` is
    unknown, or when ``options`` are of another format or out of range."""
    cls = options_for(name)
    if options is None:
        options = cls()
    elif type(options) is not cls:
        raise ValueError(f"format {name!r} takes {cls.__name__}, got {type(options).__name__}")
    return DECODERS[name](options)


def parse_options(name: str, pairs: list[str]) -> DecoderOptions:
    """Format ``name``'s options from ``KEY=VALUE`` texts (``decode --decoder-option``):
    values as in TOML (true/false, numbers, text; a comma list for a tuple field)."""
    cls = options_for(name)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = get_type_hints(cls)
    values: dict[str, Any] = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        key = key.strip()
        if not sep or key not in fields:
            keys = ", ".join(sorted(fields)) or "none"
            raise ValueError(f"decoder option {pair!r}: expected KEY=VALUE, keys: {keys}")
        value = _value(key, text.strip(), getattr(cls(), key))
        allowed = _allowed(hints[key])
        items = value if isinstance(value, tuple) else (value,)
        if allowed and any(v not in allowed for v in items):
            raise ValueError(
                f"decoder option {key}: got {text.strip()!r}, allowed: {', '.join(allowed)}"
            )
        values[key] = value
    return cls(**values)


def _allowed(tp: Any) -> tuple[str, ...]:
    """The values a Literal field (or a tuple of them) allows; () for other fields."""
    if get_origin(tp) is tuple:
        tp = get_args(tp)[0]
    return tuple(get_args(tp)) if get_origin(tp) is Literal else ()


def _value(key: str, text: str, default: Any) -> Any:
    if isinstance(default, bool):
        if text not in ("true", "false"):
            raise ValueError(f"decoder option {key}: expected true or false, got {text!r}")
        return text == "true"
    try:
        if isinstance(default, int):
            return int(text)
        if isinstance(default, float):
            return float(text)
    except ValueError:
        raise ValueError(f"decoder option {key}: expected a number, got {text!r}") from None
    if isinstance(default, tuple):
        return tuple(t.strip() for t in text.split(",") if t.strip())
    return text
