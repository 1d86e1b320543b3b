"""The fusion node's bookkeeping, without sockets: each (vehicle, sequence) fused once and
in order, gaps waited for, boats joining with their first sub-map's own origin."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from link_helpers import offline_service

from cslam_hil.config import LinkProtocolConfig
from cslam_hil.link.codec import SubmapMessage, quantize
from cslam_hil.link.endpoint import Received
from cslam_hil.messages import ClosedSubmap
from cslam_hil.runtime.clock import ReplayClock
from cslam_hil.runtime.fusion_node import FusionNode
from cslam_hil.runtime.fusion_node_service import FusionNodeService


def test_submaps_are_fused_once_in_order_and_origins_match_a_direct_fusion(
    real_submaps: list[tuple[int, ClosedSubmap]],
) -> None:
    boat1 = [quantize(c) for _, c in real_submaps if c.vehicle_id == 1]
    assert [c.sequence for c in boat1] == [0, 1, 2, 3, 4]
    service = offline_service(FusionNode({}))
    deliver = [boat1[1], boat1[0], boat1[1], boat1[3]]  # reordered, a duplicate, a gap
    for c in deliver:
        service._on_message(Received(1, SubmapMessage(c, 0)))
    assert service.stats.submaps_duplicate == 1
    first = service.fuse_pending(10)
    assert set(first) == {"boat1"}
    assert first["boat1"].submap == 2
    assert service.stats.joined == 1
    assert service.stats.joined_late == 0
    service._on_message(Received(1, SubmapMessage(boat1[0], 0)))  # fused already
    assert service.stats.submaps_duplicate == 2
    service._on_message(Received(1, SubmapMessage(boat1[2], 0)))
    second = service.fuse_pending(20)
    assert second["boat1"].submap == 4
    assert service.stats.submaps_fused == 4
    # The same sub-maps fused directly, in order, by a node that knew the boat from the
    # start (at the plane's origin, where its first sub-map opened on GNSS).
    ref = FusionNode({"boat1": 1})
    for c in boat1[:4]:
        reply = ref.fuse({"boat1": c}, 0)["boat1"]
    assert second["boat1"].origin == reply.origin
    assert second["boat1"].covariance == reply.covariance


def test_a_boat_heard_first_mid_mission_joins_at_its_own_origin(
    real_submaps: list[tuple[int, ClosedSubmap]],
) -> None:
    late = quantize([c for _, c in real_submaps if c.vehicle_id == 2][3])
    assert late.sequence == 3
    assert np.abs(np.asarray(late.origin)).max() > 1.0  # not the plane's origin
    node = FusionNode({})
    service = offline_service(node)
    service._on_message(Received(2, SubmapMessage(late, 4)))
    service._on_message(Received(7, SubmapMessage(late, 4)))  # not one of ours
    service._on_message(Received(1, SubmapMessage(late, 4)))  # boat 1 sending boat 2's
    assert service.stats.foreign == 2
    (reply,) = service.fuse_pending(0).values()
    assert service.stats.joined_late == 1
    assert reply.submap == 4
    # Its sub-map was placed at its origin: the fused origin of the next sub-map is the
    # origin composed with the sub-map's final pose, to within the fusion's corrections.
    o = np.asarray(late.origin)
    x = np.asarray(late.state[:3])
    c, s = np.cos(o[2]), np.sin(o[2])
    expected = [o[0] + c * x[0] - s * x[1], o[1] + s * x[0] + c * x[1]]
    assert np.hypot(*(np.asarray(reply.origin[:2]) - expected)) < 0.5


def test_service_checks_its_vehicles() -> None:
    link = LinkProtocolConfig(url="udpin:127.0.0.1:0", require_signing=False)
    with pytest.raises(ValueError, match="not in vehicles"):
        FusionNodeService(FusionNode({"x": 5}), 250, link, ReplayClock(), vehicles={"y": 5})
    with pytest.raises(ValueError, match="collect_timeout_s"):
        FusionNodeService(FusionNode({}), 250, link, ReplayClock(), collect_timeout_s=0)
    assert dataclasses.asdict(offline_service(FusionNode({})).stats)["rounds"] == 0
