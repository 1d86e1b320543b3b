"""Byte streams (serial, TCP, UDP, file) behind one interface, and recorded-stream emulators."""

from cslam_drivers.transport.base import (
    ByteStream,
    ReconnectPolicy,
    TransportClosedError,
    TransportStats,
)
from cslam_drivers.transport.capture import Capture, CaptureChunk
from cslam_drivers.transport.emulator import (
    EmulatorOptions,
    EmulatorStats,
    PtyEmulator,
    TcpServerEmulator,
    UdpEmulator,
)
from cslam_drivers.transport.file import FileStream
from cslam_drivers.transport.serial_port import SerialOptions, SerialStream
from cslam_drivers.transport.tcp import TcpClientStream, TcpOptions
from cslam_drivers.transport.udp import UdpOptions, UdpReceiver

__all__ = [
    "ByteStream",
    "Capture",
    "CaptureChunk",
    "EmulatorOptions",
    "EmulatorStats",
    "FileStream",
    "PtyEmulator",
    "ReconnectPolicy",
    "SerialOptions",
    "SerialStream",
    "TcpClientStream",
    "TcpOptions",
    "TcpServerEmulator",
    "TransportClosedError",
    "TransportStats",
    "UdpEmulator",
    "UdpOptions",
    "UdpReceiver",
]
