"""The message base: frozen, keyword-only, stamped in integer nanoseconds."""

from __future__ import annotations

import dataclasses

import pytest

from cslam_hil.messages import Message, Stamp


def test_message_is_frozen_and_keeps_stamps() -> None:
    msg = Message(host_mono_ns=5, host_utc_ns=1_700_000_000_000_000_000, device_ns=None)
    assert (msg.host_mono_ns, msg.host_utc_ns, msg.device_ns, msg.sensor) == (
        5,
        1_700_000_000_000_000_000,
        None,
        "",
    )
    with pytest.raises(dataclasses.FrozenInstanceError):
        msg.host_mono_ns = 6  # type: ignore[misc]


def test_stamp_fields() -> None:
    stamp = Stamp(host_mono_ns=1, host_utc_ns=2)
    assert dataclasses.astuple(stamp) == (1, 2)
