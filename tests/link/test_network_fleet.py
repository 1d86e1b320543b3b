"""Two boat daemons and the fusion node over the real link (signed MAVLink 2 on 127.0.0.1),
against the same fleet over the in-memory link: the origins arrive and are applied, the
estimates agree within the float32 quantization, and a boat's log with link events replays
bit-identically."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
from link_helpers import Fleets

from cslam_hil.recording import read_messages
from cslam_hil.recording.estimate_record import estimate_document
from cslam_hil.runtime.replay import replay

# Measured by test_quantization (origin differences ~1e-6 m); the closed loop (origins
# fed back into the next sub-maps) must stay in the same range.
POSITION_TOLERANCE_M = 1e-4
YAW_TOLERANCE_RAD = 1e-5


def _estimates(mcap: Path) -> np.ndarray:
    messages = read_messages(mcap, ["/estimate"])[0]
    return np.array(
        [estimate_document(m.message_encoding, m.data)["pose_global"] for m in messages]
    )


def test_origins_arrive_over_the_network_and_are_applied(fleets: Fleets) -> None:
    udp = fleets.udp
    assert udp.fusions == fleets.memory.fusions == 5
    health = udp.link_health
    print(f"\nnetwork fleet link health: {json.dumps(health)}")
    node = health["node"]
    assert node["rounds"] == 5
    assert node["submaps_fused"] == 10
    assert node["origins_sent"] == 10
    assert node["late_answers"] == 0
    assert node["submaps_duplicate"] == 0
    for name in ("boat1", "boat2"):
        h = health[name]
        assert h["close_requests"] == 5
        assert h["origins_applied"] == 5
        assert h["origins_stale"] == 0
        assert h["submaps_delivered"] == 5
        assert h["pending_submaps"] == 0
        assert h["framing"]["bad_signature"] == 0
        assert h["framing"]["unsigned_rejected"] == 0
        # What the daemon recorded: each close request and origin as a link event.
        live, _ = read_messages(udp.mcaps[name], topics=["/link/in", "/health"])
        events = [m.json() for m in live if m.topic == "/link/in"]
        assert Counter(e["kind"] for e in events) == {"close_submap": 5, "origin": 5}
        assert [e["round"] for e in events] == [1, 1, 2, 2, 3, 3, 4, 4, 5, 5]
        # The boat applied them: its estimator counted the origins from the link.
        # (/health is written once a second: its last record precedes the last fusion.)
        last = [m.json() for m in live if m.topic == "/health"][-1]
        assert last["estimator"]["submap"]["origin_from_link"] == 4
        assert last["link"]["origins_applied"] == 4  # the link's counters are in /health
        assert last["link"]["framing"]["tunnels_received"] > 0
    # The node recorded every sub-map it received and every fusion.
    rec, _ = read_messages(udp.fusion_mcap, topics=["/link/submap", "/fusion/summary"])
    assert Counter(m.topic for m in rec) == {"/link/submap": 10, "/fusion/summary": 5}


def test_network_fleet_matches_the_in_memory_fleet_within_float32(fleets: Fleets) -> None:
    for name, mcap in fleets.memory.mcaps.items():
        a, b = _estimates(mcap), _estimates(fleets.udp.mcaps[name])
        assert a.shape == b.shape
        assert len(a) > 100
        dxy = float(np.hypot(*(a[:, :2] - b[:, :2]).T).max())
        dyaw = float(np.abs(np.remainder(a[:, 2] - b[:, 2] + np.pi, 2 * np.pi) - np.pi).max())
        print(f"\n{name}: network vs in-memory estimates: {dxy:.3e} m, {dyaw:.3e} rad")
        assert 0.0 < dxy < POSITION_TOLERANCE_M  # float32 shows, and stays tiny
        assert dyaw < YAW_TOLERANCE_RAD
    fused_a = [e["global_features"] for e in fleets.memory.node_events]
    fused_b = [e["global_features"] for e in fleets.udp.node_events]
    assert fused_a == fused_b


def test_boat_log_with_network_link_events_replays_bit_identically(
    fleets: Fleets, tmp_path: Path
) -> None:
    for name, mcap in fleets.udp.mcaps.items():
        out = tmp_path / f"{name}_replayed.mcap"
        replay(mcap, out)
        live = [m.data for m in read_messages(mcap, ["/estimate"])[0]]
        again = [m.data for m in read_messages(out, ["/estimate"])[0]]
        assert live == again
        assert len(live) > 100
        # Without the link's events it is another run (a single boat): the test can fail.
        alone = tmp_path / f"{name}_alone.mcap"
        replay(mcap, alone, apply_link=False)
        assert [m.data for m in read_messages(alone, ["/estimate"])[0]] != live
