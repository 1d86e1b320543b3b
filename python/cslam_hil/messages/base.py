"""Stamps and the base of every message."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Stamp:
    """When bytes arrived at the host: monotonic and UTC clocks read at the same instant."""

    host_mono_ns: int
    host_utc_ns: int


@dataclass(frozen=True, slots=True, kw_only=True)
class Message:
    """Base of all messages: the arrival stamps and, when the sensor provides it, its own time.

    ``sensor`` names the configured sensor that produced the message (``"gps0"``, ``"dvl"``);
    parsers leave it empty and sources fill it in.
    """

    host_mono_ns: int
    host_utc_ns: int
    device_ns: int | None = None
    sensor: str = ""
