"""Water Linked JSON lines with hostile values: every field of a report replaced by a wrong
type, an integer too large for a float, an infinity or a value nested too deeply. The stream
decoder counts such a line and goes on (it raised TypeError, OverflowError or ValueError out
of ``feed`` on main, and ``decode`` printed a traceback)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from cslam_drivers.dvl.waterlinked import WaterLinkedDecoder
from cslam_hil.cli.main import main
from cslam_hil.messages import DvlDeadReckoning, DvlVelocity, Stamp

DATA = Path(__file__).resolve().parents[1] / "data"
STAMP = Stamp(host_mono_ns=1, host_utc_ns=2)
pytestmark = pytest.mark.faults  # part of the fault suite (tests/faults/conftest.py)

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


def test_decode_reads_on_after_the_issue_lines(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # ``decode`` printed a traceback on these bytes on main.
    velocity, _ = _reports()
    path = tmp_path / "dvl.jsonl"
    path.write_bytes(
        _with_hostile(velocity, ("transducers", 0, "id"), '"x"')
        + _with_hostile(velocity, ("vy",), "1" + "0" * 400)
        + json.dumps(velocity).encode()
        + b"\n"
    )
    assert main(["decode", "--format", "waterlinked", str(path)]) == 0
    captured = capsys.readouterr()
    assert len(captured.out.splitlines()) == 1
    assert "2 errors" in captured.err
