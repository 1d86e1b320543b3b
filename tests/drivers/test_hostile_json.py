"""JSON inputs with hostile values: every field of a Water Linked report replaced by a wrong
type, an integer too large for a float, an infinity or a value nested too deeply, and SICK
JSON captures of the wrong structure. The stream decoder counts such a line and goes on
(it used to raise TypeError, OverflowError or ValueError out of ``feed``); the capture
loader skips the bad entries, counts them and loads the rest."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from cslam_drivers.captures import load_capture, sick_capture_payloads
from cslam_drivers.dvl.waterlinked import WaterLinkedDecoder
from cslam_drivers.laser.sick import encode_cola_b
from cslam_drivers.transport.capture import SkippedPart
from cslam_hil.messages import DvlDeadReckoning, DvlVelocity, Stamp

DATA = Path(__file__).resolve().parents[1] / "data"
STAMP = Stamp(host_mono_ns=1, host_utc_ns=2)

# As JSON text: what json.loads makes of them is what the decoder must survive.
HOSTILE = [
    '"x"',
    "null",
    "[]",
    "{}",
    "true",
    "1" + "0" * 400,  # an int no float holds
    "1e400",  # parses as inf
    "-1e400",
    "7" * 5000,  # beyond Python's int-from-string digit limit (ValueError in json)
    "[" * 5000 + "]" * 5000,  # RecursionError in json (and under the 16 kB line limit)
]
_MARK = "\x00HOSTILE\x00"


def _reports() -> tuple[dict[str, Any], dict[str, Any]]:
    lines = (DATA / "waterlinked" / "good.jsonl").read_text().splitlines()
    velocity, position = json.loads(lines[0]), json.loads(lines[1])
    assert velocity["type"] == "velocity"
    assert position["type"] == "position_local"
    return velocity, position


def _with_hostile(report: dict[str, Any], path: tuple[Any, ...], value: str) -> bytes:
    """``report`` with the value at ``path`` (keys and list indices) replaced by the JSON
    text ``value``."""
    copy = json.loads(json.dumps(report))
    node = copy
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = _MARK
    return json.dumps(copy).replace(json.dumps(_MARK), value).encode() + b"\n"


def _paths() -> list[tuple[str, tuple[Any, ...]]]:
    velocity, position = _reports()
    out: list[tuple[str, tuple[Any, ...]]] = []
    for key in velocity:
        out.append(("velocity", (key,)))
    for key in velocity["transducers"][1]:
        out.append(("velocity", ("transducers", 1, key)))
    out.append(("velocity", ("transducers", 2)))
    out.append(("velocity", ("covariance", 1, 2)))
    out.append(("velocity", ("covariance", 0)))
    for key in position:
        out.append(("position", (key,)))
    return out


@pytest.mark.parametrize(("kind", "path"), _paths(), ids=lambda p: str(p))
def test_waterlinked_decoder_counts_a_hostile_value_and_decodes_the_next_line(
    kind: str, path: tuple[Any, ...]
) -> None:
    velocity, position = _reports()
    report = velocity if kind == "velocity" else position
    good = json.dumps(report).encode() + b"\n"
    for value in HOSTILE:
        dec = WaterLinkedDecoder()
        out = dec.feed(_with_hostile(report, path, value) + good, STAMP)
        out += dec.flush(STAMP)
        # Each line is one outcome: a report, a counted error or an ignored report.
        assert dec.stats.frames + dec.stats.errors + dec.ignored == 2, value[:20]
        assert out, value[:20]
        assert type(out[-1]) is (DvlVelocity if kind == "velocity" else DvlDeadReckoning)
        last = out[-1]
        if isinstance(last, DvlVelocity):
            assert last.velocity_mps == (0.412, -0.021, 0.003)
            for m in out:  # a hostile value that got through is a finite one
                assert isinstance(m, DvlVelocity)
                assert all(abs(c) < 1e300 for c in m.covariance_mps2 or ())


def test_the_issue_lines_are_errors_by_reason() -> None:
    velocity, _ = _reports()
    good = json.dumps(velocity).encode() + b"\n"
    dec = WaterLinkedDecoder()
    out = dec.feed(_with_hostile(velocity, ("transducers", 0, "id"), '"x"'), STAMP)
    out += dec.feed(_with_hostile(velocity, ("vy",), "1" + "0" * 400), STAMP)
    out += dec.feed(good, STAMP)
    assert len(out) == 1
    assert dec.stats.error_kinds == {"transducer id: not an integer": 1, "vy: out of range": 1}


def _sick_entry(t: object, payload: bytes | str) -> dict[str, Any]:
    hex_text = payload.hex(":") if isinstance(payload, bytes) else payload
    tcp = {"tcp.payload": hex_text, "Timestamps": {"tcp.time_relative": t}}
    return {"_source": {"layers": {"tcp": tcp}}}


def test_sick_json_capture_with_wrong_entries_loads_the_rest(tmp_path: Path) -> None:
    good = [encode_cola_b(b"sSN LMDscandata " + bytes([i])) for i in range(3)]
    entries: list[Any] = [
        _sick_entry("0.0", good[0]),
        {"_source": {"layers": {}}},  # KeyError before
        {"_source": []},  # TypeError before
        _sick_entry(10**400, good[1]),  # OverflowError before
        _sick_entry("nan", good[1]),
        _sick_entry("0.5", "zz:qq"),  # not hex
        "not an object",
        _sick_entry("1.0", good[1]),
        _sick_entry("2.0", good[2]),
    ]
    text = json.dumps(entries)
    path = tmp_path / "capture.json"
    path.write_text(text)
    capture = load_capture("cola-b", path)
    assert [c.data for c in capture] == good
    assert [(s.reason, s.count) for s in capture.skipped] == [("bad capture entry", 6)]
    skipped: list[SkippedPart] = []
    assert len(sick_capture_payloads(path, skipped=skipped)) == 3
    assert tuple(skipped) == capture.skipped


@pytest.mark.parametrize(
    "text", ["{}", "[1, 2", "[" * 50_000 + "]" * 50_000, '{"_source": 1}', "\xff"]
)
def test_sick_json_capture_that_is_no_list_of_entries_is_a_clear_error(
    tmp_path: Path, text: str
) -> None:
    path = tmp_path / "capture.json"
    path.write_bytes(text.encode("latin-1"))
    with pytest.raises(ValueError, match=r"capture\.json"):
        load_capture("cola-b", path)
