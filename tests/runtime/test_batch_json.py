"""Decoded batch records: the encoder's one pass writes what the careful conversion does."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cslam_hil.messages import DvlVelocity, Heading
from cslam_hil.messages.dvl import DvlFrame, DvlTracking
from cslam_hil.messages.heading import HeadingReference
from cslam_hil.recording.json_text import batch_json, field_names, jsonable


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
