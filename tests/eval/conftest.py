"""MRCLAM Dataset 6 raw loaded once for the evaluation tests that only read it."""

from __future__ import annotations

from pathlib import Path

import pytest

from cslam_hil.datasets.mrclam import MrclamDataset, load_mrclam


@pytest.fixture(scope="session")
def mrclam_dataset6(shared_data: Path) -> MrclamDataset:
    # Read-only for its users: slices and injected faults are copies (dataclasses.replace).
    return load_mrclam(shared_data / "mrclam" / "MRCLAM_Dataset6")
