"""A boat without its node: closed sub-maps wait encoded, in order, and none is dropped."""

from __future__ import annotations

import socket
from pathlib import Path

from cslam_hil.config import parse_config
from cslam_hil.link.codec import SubmapMessage, encode
from cslam_hil.messages import ClosedSubmap
from cslam_hil.runtime.boat_link import BoatLink
from cslam_hil.runtime.clock import WallClock
from cslam_hil.runtime.wiring import build_core


def test_submaps_wait_encoded_while_the_node_is_away(
    real_submaps: list[tuple[int, ClosedSubmap]], key_file: Path
) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # nobody listens there once closed
    cfg = parse_config(
        {
            "vehicle_id": 1,
            "link": {"enabled": True, "url": f"udpout:127.0.0.1:{port}", "key_file": str(key_file)},
        }
    )
    core = build_core(cfg)
    link = BoatLink(cfg, core, WallClock(), WallClock())  # never started: the node is away
    submaps = [sm for _, sm in real_submaps]  # (both boats': only the queue is tested)
    assert len(submaps) >= 3
    for sm in submaps:
        for listener in core.submap_listeners:  # what the core calls when it closes one
            listener(sm)
    encoded = [encode(SubmapMessage(sm, 0))[1] for sm in submaps]
    assert link.pending == len(submaps)
    assert link.pending_bytes == sum(len(e) for e in encoded)
    assert link.health()["pending_bytes"] == link.pending_bytes
