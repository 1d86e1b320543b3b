"""Sensor drivers for cslam-hil: bytes from serial ports, sockets and recorded captures
turned into the typed, time-stamped messages of :mod:`cslam_hil.messages`."""

__all__: list[str] = []
