"""Our JSON schemas of the Foxglove views against the official ones foxglove-sdk carries.

foxglove-sdk ships the official Foxglove schemas as protobuf descriptors (what it would
write for protobuf channels); the recording and the live view use JSON, whose schemas are
ours. Every property we declare must be a field of the official message of that name: a
descriptor holds each field's name as a string, nested messages' included.
"""

from __future__ import annotations

from typing import Any

import foxglove.messages as fm
import pytest

from cslam_hil.recording.schemas import SCHEMAS


def _names(schema: dict[str, Any], out: set[str]) -> set[str]:
    for name, sub in schema.get("properties", {}).items():
        out.add(name)
        if isinstance(sub, dict):
            _names(sub, out)
            if isinstance(sub.get("items"), dict):
                _names(sub["items"], out)
    return out


# Times are {sec, nsec} in Foxglove's JSON encoding, google.protobuf.Timestamp in protobuf.
_JSON_TIME = {"sec", "nsec"}
FOXGLOVE = sorted(name for name in SCHEMAS if name.startswith("foxglove."))


def test_every_foxglove_view_has_an_official_schema() -> None:
    assert set(FOXGLOVE) == {
        "foxglove.PoseInFrame",
        "foxglove.FrameTransform",
        "foxglove.LocationFix",
        "foxglove.LaserScan",
        "foxglove.PointCloud",
        "foxglove.SceneUpdate",
        "foxglove.Log",
    }


@pytest.mark.parametrize("name", FOXGLOVE)
def test_our_properties_are_fields_of_the_official_message(name: str) -> None:
    official = getattr(fm, name.split(".", 1)[1]).get_schema()
    assert official.name == name
    assert official.encoding == "protobuf"
    descriptor = bytes(official.data)
    ours = _names(SCHEMAS[name], set()) - _JSON_TIME
    missing = sorted(p for p in ours if p.encode() not in descriptor)
    assert not missing, f"{name}: not in the official schema: {missing}"
    # The check can fail: a misspelt field is not in the descriptor.
    assert b"frame_idd" not in descriptor
