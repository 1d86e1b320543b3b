"""The laser record's fast ranges encoder gives the same JSON values as the general one."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cslam_hil.recording.json_text import _ranges_json, ranges_json_text


def test_hand_example() -> None:
    text = ranges_json_text(np.array([0.0, 5.1234, 12.5, np.nan, 10.0, 100.00004, np.inf]))
    assert text == "[  0.0000,  5.1234, 12.5000,    null, 10.0000,100.0000,    null]"


@pytest.mark.parametrize("scale", [1e-3, 1.0, 20.0, 80.0, 1e3, 1e6])
def test_random_scans_parse_to_the_same_floats(scale: float) -> None:
    rng = np.random.default_rng(int(scale * 1000) % 2**32)
    for trial in range(200):
        a = rng.random(int(rng.integers(1, 700))) * scale
        if trial % 3 == 0:
            a = np.round(a, 3)  # millimetre scanners
        if trial % 4 == 0:
            a[rng.integers(0, a.size, 3)] = [np.nan, np.inf, 9.99995]
        got = json.loads(ranges_json_text(a))
        want = _ranges_json(a)
        assert [repr(v) for v in got] == [repr(v) for v in want]


@pytest.mark.parametrize("ranges", [[], [-0.0, 1.0], [-1.0, 2.0], [1e12], [np.nan], [-np.inf, 3.0]])
def test_edge_cases_take_the_general_path(ranges: list[float]) -> None:
    a = np.array(ranges, dtype=np.float64)
    got = json.loads(ranges_json_text(a))
    assert [repr(v) for v in got] == [repr(v) for v in _ranges_json(a)]


@pytest.mark.parametrize("scale", [1e-3, 1.0, 9.99, 20.0, 80.0, 999.0, 9999.4])
def test_table_lookup_writes_the_digit_paths_text(scale: float) -> None:
    # Below 10 km the integer part and the places are looked up as text; the characters
    # are those of the digit-by-digit path (the one used beyond), nulls included.
    from cslam_hil.recording.json_text import _ranges_text_digits

    rng = np.random.default_rng(int(scale * 10) + 7)
    for trial in range(150):
        a = rng.random(int(rng.integers(1, 700))) * scale
        if trial % 4 == 0:
            a[rng.integers(0, a.size, 3)] = [np.nan, np.inf, 9.99995]
        if trial % 5 == 0:
            a[0] = 0.0
        finite = np.isfinite(a)
        tenths_mm = np.rint(np.where(finite, a, 0.0) * 1e4).astype(np.int64)
        assert ranges_json_text(a) == _ranges_text_digits(tenths_mm, finite)
