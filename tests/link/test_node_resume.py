"""A fusion node taking over from another's log: the global map and the origins rebuilt bit
for bit, sub-maps fused once across the takeover, a killed node's log resumed up to its
last flush, bad logs refused with the file named."""

from __future__ import annotations

from pathlib import Path

import pytest
from link_helpers import NODE_FLEET, Fleets, offline_service

from cslam_hil.link.codec import SubmapMessage, quantize
from cslam_hil.link.endpoint import Received
from cslam_hil.messages import ClosedSubmap
from cslam_hil.recording import McapRecorder, read_messages
from cslam_hil.runtime.fusion_node import FusionNode
from cslam_hil.runtime.fusion_node_service import FusionNodeService

FLEET = NODE_FLEET


Snapshot = tuple[bytes, bytes, dict[int, tuple[bytes, bytes]]]


def _snapshot(node: FusionNode) -> Snapshot:
    c = node.clsf
    origins = {}
    for vid in node.vehicles.values():
        o, P = c.origin(vid)
        origins[vid] = (o.tobytes(), P.tobytes())
    return c.state.tobytes(), c.covariance.tobytes(), origins


def _deliver(service: FusionNodeService, *submaps: ClosedSubmap) -> None:
    for c in submaps:
        service._on_message(Received(c.vehicle_id, SubmapMessage(c, service.round)))


def _round(service: FusionNodeService, *submaps: ClosedSubmap) -> dict[str, object]:
    service.round += 1
    _deliver(service, *submaps)
    return dict(service.fuse_pending(1000 * service.round))


@pytest.fixture
def submaps(real_submaps: list[tuple[int, ClosedSubmap]]) -> dict[int, list[ClosedSubmap]]:
    out: dict[int, list[ClosedSubmap]] = {1: [], 2: []}
    for _, c in real_submaps:
        out[c.vehicle_id].append(quantize(c))
    assert [c.sequence for c in out[1]] == [0, 1, 2, 3, 4]
    assert [c.sequence for c in out[2]] == [0, 1, 2, 3, 4]
    return out


def _original(
    path: Path, s: dict[int, list[ClosedSubmap]]
) -> tuple[FusionNodeService, list[Snapshot], list[tuple[int, int]]]:
    """Three rounds: both boats; boat 1 twice in one round while boat 2 has a gap; boat 2
    fills it. The file size after each round's sub-maps came (each is flushed as it comes)
    and after its fusion, for cutting the log short."""
    rec = McapRecorder(path, chunk_size=1 << 30, compression="none")
    a = offline_service(FusionNode({}, recorder=rec))
    snaps, sizes = [], []
    for batch in ((s[1][0], s[2][0]), (s[1][1], s[1][2], s[2][2]), (s[2][1], s[1][3])):
        a.round += 1
        _deliver(a, *batch)
        came = path.stat().st_size
        a.fuse_pending(1000 * a.round)
        rec.flush()
        snaps.append(_snapshot(a.node))
        sizes.append((came, path.stat().st_size))
    rec.close()
    a.node.recorder = None  # the old node goes on without a log (the reference)
    return a, snaps, sizes


def test_a_node_resumed_from_the_log_has_the_same_map_and_continues(
    submaps: dict[int, list[ClosedSubmap]], tmp_path: Path
) -> None:
    log = tmp_path / "old.mcap"
    a, snaps, _ = _original(log, submaps)
    assert a.stats.submaps_fused == 7
    assert len(a.node.events) == 5  # rounds 2 and 3 fused a boat twice
    b = offline_service(FusionNode({}, recorder=McapRecorder(tmp_path / "new.mcap")))
    report = b.resume(str(log))
    assert report.complete
    assert (report.round, report.fusions, report.submaps_fused) == (3, 5, 7)
    assert report.submaps_pending == 0
    assert _snapshot(b.node) == snaps[-1]  # state, covariance and origins, bit for bit
    assert b.node.vehicles == a.node.vehicles
    assert b.round == a.round
    # A boat resending what the old node fused (its acknowledgement was lost) is dropped.
    _deliver(b, submaps[1][3], submaps[2][2])
    assert b.stats.submaps_duplicate == 2
    assert b.stats.submaps_received == 0
    # The next round is the one the old node would have done.
    nxt = (submaps[1][4], submaps[2][3])
    ra, rb = _round(a, *nxt), _round(b, *nxt)
    assert rb == ra
    assert set(rb) == {"boat1", "boat2"}
    assert _snapshot(b.node) == _snapshot(a.node)
    assert b.node.events[-1]["round"] == 4
    # The new node's log holds everything again: a third node takes over from it.
    assert b.node.recorder is not None
    b.node.recorder.close()
    c = offline_service(FusionNode({}))
    assert c.resume(str(tmp_path / "new.mcap")).fusions == 6
    assert c.round == b.round == 4
    assert _snapshot(c.node) == _snapshot(a.node)


def test_a_killed_nodes_log_resumes_from_its_last_flush(
    submaps: dict[int, list[ClosedSubmap]], tmp_path: Path
) -> None:
    log = tmp_path / "old.mcap"
    _, snaps, sizes = _original(log, submaps)
    data = log.read_bytes()
    # Killed while round 3's first sub-map was being written (inside its chunk).
    cut = tmp_path / "killed.mcap"
    cut.write_bytes(data[: (sizes[1][1] + sizes[2][0]) // 2])
    b = offline_service(FusionNode({}))
    report = b.resume(str(cut))
    assert not report.complete
    assert (report.round, report.fusions, report.submaps_fused) == (2, 3, 4)
    assert report.submaps_pending == 1  # boat 2's sequence 2, waiting for its 1
    assert _snapshot(b.node) == snaps[1]
    # Round 3 as the old node did it: boat 2's gap filled, both of its sub-maps fused.
    _round(b, submaps[2][1], submaps[1][3])
    assert _snapshot(b.node) == snaps[2]
    assert b.stats.submaps_fused == 3
    # Killed after round 3's sub-maps came, before its fusion: they wait in the new node.
    cut.write_bytes(data[: sizes[2][0]])
    c = offline_service(FusionNode({}))
    report = c.resume(str(cut))
    assert (report.round, report.fusions, report.submaps_pending) == (3, 3, 3)
    _deliver(c, submaps[2][1])  # a resend of one that came: not fused twice
    assert c.stats.submaps_duplicate == 1
    _round(c)
    assert _snapshot(c.node) == snaps[2]


def test_a_received_submap_is_on_file_before_it_is_acknowledged(
    submaps: dict[int, list[ClosedSubmap]], tmp_path: Path
) -> None:
    rec = McapRecorder(tmp_path / "live.mcap", compression="none")
    service = offline_service(FusionNode({}, recorder=rec))
    _deliver(service, submaps[1][0])  # the ACK would go out after this returns
    got, report = read_messages(tmp_path / "live.mcap", ["/link/submap"])
    assert not report.complete
    assert [m.json()["sequence"] for m in got] == [0]
    rec.close()


def test_the_log_of_a_real_node_over_udp_is_rebuilt_exactly(fleets: Fleets) -> None:
    """The desk rig's node (boats and node on 127.0.0.1): its last global map and the
    origins the boats received, against a node rebuilt from its log."""
    udp = fleets.udp
    b = offline_service(FusionNode(dict(FLEET)))  # the rig's node knew its boats from the start
    report = b.resume(str(udp.fusion_mcap))
    assert report.complete
    assert report.fusions == udp.fusions == 5
    last_map = read_messages(udp.fusion_mcap, ["/fusion/map"])[0][-1].json()["features"]
    rebuilt = b.node.global_features()
    assert len(rebuilt) == len(last_map) > 10
    for (p, P), f in zip(rebuilt, last_map, strict=True):
        assert p.tolist() == [f["x_m"], f["y_m"]]
        assert P.tolist() == f["P_xy_m2"]
    for name, vid in FLEET.items():
        events = [m.json() for m in read_messages(udp.mcaps[name], ["/link/in"])[0]]
        sent = [e for e in events if e["kind"] == "origin"][-1]
        o, P = b.node.clsf.origin(vid)
        assert o.tolist() == sent["origin"]
        assert (0.5 * (P + P.T)).reshape(-1).tolist() == sent["covariance"]


def test_bad_logs_are_refused_naming_the_file(
    submaps: dict[int, list[ClosedSubmap]], tmp_path: Path
) -> None:
    missing = tmp_path / "missing.mcap"
    with pytest.raises(ValueError, match=f"{missing}: cannot read"):
        offline_service(FusionNode({})).resume(str(missing))
    text = tmp_path / "notes.mcap"
    text.write_text("not a recording\n")
    with pytest.raises(ValueError, match=f"{text}: not an MCAP file"):
        offline_service(FusionNode({})).resume(str(text))
    boat = tmp_path / "boat.mcap"
    with McapRecorder(boat) as rec:
        rec.write_json("/estimate", "cslam.Message", {"x": 1}, 1)
    with pytest.raises(ValueError, match=f"{boat}: not a fusion node log"):
        offline_service(FusionNode({})).resume(str(boat))
    log = tmp_path / "old.mcap"
    _original(log, submaps)
    other = offline_service(FusionNode({}), {"boat1": 1})
    with pytest.raises(ValueError, match=f"{log}: sub-map of vehicle 2, which is not one"):
        other.resume(str(log))
    busy = offline_service(FusionNode({}))
    _round(busy, submaps[1][0])
    with pytest.raises(ValueError, match="fresh fusion node service"):
        busy.resume(str(log))
    # Another fusion configuration would give another map: refused, not silently diverged.
    from cslam_hil.core.clsf import FusionOptions
    from cslam_hil.runtime.fusion_node import FusionNodeOptions

    strict = FusionNodeOptions(fusion=FusionOptions(association="gated", innovation_jitter_m2=0.25))
    with pytest.raises(ValueError, match=f"{log}: re-fusing the fusion at t_ns"):
        offline_service(FusionNode({}, strict)).resume(str(log))


def test_fusion_node_command_resumes_or_names_the_bad_file(
    fleets: Fleets, key_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import socket

    from cslam_hil.cli.main import main

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cfg = tmp_path / "node.toml"
    cfg.write_text(
        'name = "shore"\n[vehicles.boat1]\nvehicle_id = 1\n[vehicles.boat2]\nvehicle_id = 2\n'
        "[fusion]\nperiod_s = 1.0\ncollect_timeout_s = 0.5\n"
        f'[link]\nurl = "udpin:127.0.0.1:{port}"\nkey_file = "{key_file}"\n'
    )
    new = tmp_path / "new.mcap"
    args = ["fusion-node", "--config", str(cfg), "--mcap", str(new), "--duration", "0.3"]
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + bytes(50))
    assert main([*args, "--resume", str(bad)]) == 1
    err = capsys.readouterr().err
    assert f"shore: cannot resume: {bad}: not a fusion node log" in err
    # The rig's node log, taken over by the command (boats joining from their first
    # sub-maps, opened on GNSS at the plane's origin: the same map as the rig's node).
    assert main([*args, "--resume", str(fleets.udp.fusion_mcap)]) == 0
    err = capsys.readouterr().err
    assert f"resumed from {fleets.udp.fusion_mcap}: 5 fusions of 10 sub-maps redone" in err
    assert "next round 6" in err
    summaries = read_messages(new, ["/fusion/summary"])[0]
    assert [m.json()["round"] for m in summaries] == [1, 2, 3, 4, 5]
