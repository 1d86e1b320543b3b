"""The live view: the recording's channels over the Foxglove WebSocket protocol.

Foxglove opens ``ws://BOAT:8765`` during a mission and shows what the MCAP file will hold:
the same topics, the same schemas (recording/schemas.py: the official Foxglove protobuf
messages for the views, our JSON schemas for ours) and the same bytes, because the recorder
hands each record it writes to :meth:`LiveServer.write` as well (one encoding, two sinks).
The raw sensor channels are not served: their bytes are our own binary layout, which
Foxglove cannot show, and they are most of the volume.

The protocol is foxglove-sdk's (the Foxglove company's own server, MIT, Rust under a Python
API, abi3 wheels for x86-64 and aarch64): it runs on its own threads, sends a client only the
channels it subscribed to, and queues at most ``backlog`` messages per client, dropping the
oldest when a client reads too slowly, so a slow or vanished client never blocks the
daemon's loop. Clients get no capabilities beyond subscribing: they cannot publish, call
services or change parameters.

Each topic is served at most ``max_rate_hz`` (by log time; 0: every record): a person
watching over a radio link needs a laser scan or a pose ten times a second, not at the
sensors' rates, and each message a client receives costs the server's threads CPU of the
boat's computer (docs/running-on-a-boat.md gives the figures).
"""

from __future__ import annotations

from typing import Any

import foxglove

from cslam_hil.recording.schemas import channel_schema

__all__ = ["LiveServer"]

_SERVED = ("json", "protobuf")


class LiveServer:
    """A Foxglove WebSocket server on ``host:port`` with its own context (two servers in
    one process, as in the tests, do not share channels)."""

    def __init__(
        self, host: str, port: int, *, name: str, backlog: int = 256, max_rate_hz: float = 0.0
    ) -> None:
        if not max_rate_hz >= 0:
            raise ValueError(f"max_rate_hz must be >= 0, got {max_rate_hz}")
        self._period_ns = int(1e9 / max_rate_hz) if max_rate_hz > 0 else 0
        self._next_ns: dict[str, int] = {}
        self.decimated = 0
        self._context = foxglove.Context()
        self._server = foxglove.start_server(
            name=name,
            host=host,
            port=port,
            context=self._context,
            message_backlog_size=backlog,
        )
        self._channels: dict[str, Any] = {}
        self.messages_logged = 0
        self._closed = False

    @property
    def port(self) -> int:
        """The port actually listened on (``port = 0`` picks a free one)."""
        return int(self._server.port)

    def write(
        self,
        topic: str,
        schema_name: str,
        data: bytes,
        log_time_ns: int,
        message_encoding: str = "json",
    ) -> None:
        """One record as the recorder wrote it; records of neither JSON nor protobuf (the
        raw bytes) are skipped."""
        if message_encoding not in _SERVED or self._closed:
            return
        if self._period_ns:
            due = self._next_ns.get(topic)
            # Within one period before the due time: too soon. Further back, the clock
            # stepped back: serve it and start over from it.
            if due is not None and 0 < due - log_time_ns <= self._period_ns:
                self.decimated += 1
                return
            self._next_ns[topic] = log_time_ns + self._period_ns
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._channel(topic, schema_name, message_encoding)
        channel.log(data, log_time=log_time_ns)
        self.messages_logged += 1

    def _channel(self, topic: str, schema_name: str, message_encoding: str) -> Any:
        encoding, data = channel_schema(schema_name, message_encoding)
        channel = foxglove.Channel(
            topic,
            schema=foxglove.Schema(name=schema_name, encoding=encoding, data=data),
            message_encoding=message_encoding,
            context=self._context,
        )
        self._channels[topic] = channel
        return channel

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._server.stop()
