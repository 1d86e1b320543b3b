"""Decoded batch records: the encoder's one pass writes what the careful conversion does."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cslam_hil.messages import DvlVelocity, EstimateOut, Heading
from cslam_hil.messages.dvl import DvlFrame, DvlTracking
from cslam_hil.messages.heading import HeadingReference
from cslam_hil.recording.json_text import (
    _estimate_object,
    batch_json,
    encode_json,
    estimate_json,
    field_names,
    jsonable,
)


def _careful(obj: dict[str, object], columns: dict[str, list[object]]) -> str:
    fields = {n: [jsonable(v) for v in c] for n, c in columns.items()}
    return json.dumps({**obj, "fields": fields}, separators=(",", ":"), allow_nan=False)


def _columns(batch: list[object]) -> dict[str, list[object]]:
    names = field_names(type(batch[0]))
    return {n: [getattr(m, n) for m in batch] for n in names if n != "sensor"}


@pytest.mark.parametrize("nan", [False, True])
def test_enum_fields_and_nan(nan: bool) -> None:
    headings = [
        Heading(
            host_mono_ns=i,
            host_utc_ns=10 + i,
            heading_rad=math.nan if nan and i == 1 else 0.1 * i,
            reference=HeadingReference.MAGNETIC if i % 2 else HeadingReference.TRUE,
            sentence="HDT",
        )
        for i in range(3)
    ]
    dvl = [
        DvlVelocity(
            host_mono_ns=i,
            host_utc_ns=10 + i,
            velocity_mps=(0.5, -0.25, math.inf if nan else 0.0),
            frame=DvlFrame.FRD,
            valid=True,
            tracking=DvlTracking.BOTTOM,
        )
        for i in range(2)
    ]
    for batch in (headings, dvl):
        obj = {"type": type(batch[0]).__name__, "sensor": "s", "count": len(batch)}
        cols = _columns(list(batch))
        text = batch_json(obj, cols)
        assert text == _careful(obj, cols)
        fields = json.loads(text)["fields"]
        if batch is headings:
            assert fields["reference"] == ["true", "magnetic", "true"]
            assert (fields["heading_rad"][1] is None) == nan
        else:
            assert fields["frame"] == ["frd", "frd"]
            assert (fields["velocity_mps"][0][2] is None) == nan
    arrays: dict[str, list[object]] = {"x": [np.array([1.0, np.nan]), np.arange(3)]}
    assert batch_json({"type": "T"}, arrays) == _careful({"type": "T"}, arrays)


def _estimate(rng: np.random.Generator, **kw: object) -> EstimateOut:
    def floats(n: int) -> tuple[float, ...]:
        # Python floats and numpy float64 alike (both reach the record), of every magnitude.
        return tuple(
            np.float64(v) if k % 2 else float(v)
            for k, v in enumerate(rng.standard_normal(n) * 10.0 ** rng.integers(-12, 12, n))
        )

    fields: dict[str, object] = {
        "time_ns": int(rng.integers(0, 2**62)),
        "host_utc_ns": int(rng.integers(0, 2**62)),
        "pose": floats(3),
        "covariance": floats(9),
        "velocity_body_mps": floats(2),
        "yaw_rate_radps": 0.0,
        "degraded": bool(rng.integers(2)),
        "submap": int(rng.integers(0, 100)),
        "trigger_sensor": "gps",
        "trigger_mono_ns": None,
        "pose_local": floats(3),
        "covariance_local": floats(9),
        "origin": (0.0, -0.0, 1e-300),
        "num_features": int(rng.integers(0, 500)),
    }
    fields.update(kw)
    return EstimateOut(**fields)  # type: ignore[arg-type]


def test_estimate_record_is_the_encoders_text() -> None:
    rng = np.random.default_rng(7)
    for trigger in ("", "gps", 'odd "name"\\', "sick\u00e9"):
        for _ in range(50):
            est = _estimate(rng, trigger_sensor=trigger)
            assert estimate_json(est) == encode_json(_estimate_object(est))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_estimate_record_refuses_non_finite_values_as_the_encoder(bad: float) -> None:
    est = _estimate(np.random.default_rng(1), pose=(0.0, bad, 0.0))
    with pytest.raises(ValueError, match="Out of range float values are not JSON compliant"):
        estimate_json(est)
    huge = _estimate(np.random.default_rng(1), covariance=(1e308,) * 9)  # sums past 1e308
    assert estimate_json(huge) == encode_json(_estimate_object(huge))
