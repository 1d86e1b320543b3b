"""``/estimate`` records: the lean encoder writes what protobuf's serializer writes."""

from __future__ import annotations

import json
import math
import random

import pytest

from cslam_hil.messages import EstimateOut
from cslam_hil.recording.estimate_record import (
    _EstimateRecord,
    encode_estimate,
    estimate_document,
)


def _estimate(rng: random.Random, *, trigger: str, degraded: bool, zeros: bool) -> EstimateOut:
    def v(n: int) -> tuple[float, ...]:
        return tuple(0.0 if zeros else rng.uniform(-1e4, 1e4) for _ in range(n))

    return EstimateOut(
        time_ns=0 if zeros else rng.randrange(1, 1 << 62),
        host_utc_ns=rng.randrange(1 << 60, 1 << 62),
        host_mono_ns=rng.randrange(1 << 40, 1 << 41),
        pose=v(3),  # type: ignore[arg-type]
        covariance=v(9),
        velocity_body_mps=v(2),  # type: ignore[arg-type]
        yaw_rate_radps=0.1,
        degraded=degraded,
        submap=0 if zeros else rng.randrange(0, 500),
        trigger_sensor=trigger,
        trigger_mono_ns=None,
        pose_local=v(3),
        covariance_local=v(9),
        origin=() if zeros else v(3),
        num_features=0 if zeros else rng.randrange(0, 300),
    )


@pytest.mark.parametrize("zeros", [False, True])
def test_the_encoder_matches_protobuf_and_reads_back(zeros: bool) -> None:
    rng = random.Random(7)
    for k in range(50):
        trigger = ["", "gps", "sick_front", "é" * 70][k % 4]
        est = _estimate(rng, trigger=trigger, degraded=k % 3 == 0, zeros=zeros)
        data = encode_estimate(est)
        reference = _EstimateRecord(
            time_ns=est.time_ns,
            time_utc_ns=est.time_utc_ns,
            submap=est.submap,
            pose_local=est.pose_local,
            covariance_local=est.covariance_local,
            pose_global=est.pose,
            covariance_pose=est.covariance,
            origin=est.origin,
            num_features=est.num_features,
            velocity_body_mps=est.velocity_body_mps,
            degraded=est.degraded,
            trigger=est.trigger_sensor,
        ).SerializeToString()
        assert data == reference
        doc = estimate_document("protobuf", data)
        assert doc["time_utc_ns"] == est.time_utc_ns
        assert doc["pose_global"] == list(est.pose)
        assert doc["covariance_local"] == list(est.covariance_local)
        assert doc["trigger"] == trigger
        assert doc["degraded"] is est.degraded


def test_json_records_of_older_files_read_the_same() -> None:
    doc = {"time_ns": 5, "pose_global": [1.0, 2.0, math.pi], "trigger": ""}
    assert estimate_document("json", json.dumps(doc).encode()) == doc
    with pytest.raises(ValueError, match="does not parse"):
        estimate_document("protobuf", b"\x0a\xff\xff")
    with pytest.raises(ValueError, match="unknown"):
        estimate_document("cbor", b"")
