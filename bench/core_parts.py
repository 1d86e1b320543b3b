"""Where the boat core's CPU goes: a daemon recording's events fed in-process, part by part.

Not a ``bench_*.py`` of ``make bench``: it needs a recording. The events of one
(``bench_daemon.py --keep-mcap FILE`` writes it) are replayed through a fresh core
recording to a temporary file and sending MAVLink to a local socket, as ``bench_daemon.py``
measures "the core alone"; here the core's methods are wrapped to add up the thread CPU
time spent inside each (the wrappers' own cost, a microsecond a call, is in the figures).
Parts nest: a publication triggered by an update is inside that sensor's read, the
recording's parts inside both. The best of ``--repeat`` passes.

    .venv/bin/python bench/core_parts.py FILE.mcap [--repeat 3]
"""

from __future__ import annotations

import argparse
import collections
import functools
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bench_daemon import core_replay_inputs  # beside this file

from cslam_drivers.source import SensorSource
from cslam_hil.recording import McapRecorder
from cslam_hil.recording.boat_recorder import BoatRecorder
from cslam_hil.runtime.boat_core import BoatCore
from cslam_hil.runtime.estimator import VehicleEstimator
from cslam_hil.runtime.mavlink_out import MavlinkOutput
from cslam_hil.runtime.replay import feed_events
from cslam_hil.runtime.wiring import build_core

_SPENT: collections.Counter[str] = collections.Counter()
_CALLS: collections.Counter[str] = collections.Counter()


def _wrap(cls: type, name: str, label: Callable[[Any, tuple[Any, ...]], str]) -> None:
    inner = getattr(cls, name)

    @functools.wraps(inner)
    def timed(self: Any, *args: Any, **kwargs: Any) -> Any:
        t0 = time.thread_time_ns()
        try:
            return inner(self, *args, **kwargs)
        finally:
            key = label(self, args)
            _SPENT[key] += time.thread_time_ns() - t0
            _CALLS[key] += 1

    setattr(cls, name, timed)


def _instrument() -> None:
    _wrap(BoatCore, "on_data", lambda _, a: f"read {a[0]}")
    _wrap(BoatCore, "on_tick", lambda _, a: "tick")
    _wrap(BoatCore, "_publish", lambda _, a: f"  publication ({'update' if a[1] else 'timer'})")
    _wrap(VehicleEstimator, "apply", lambda _, a: f"  estimator {a[0]}")
    _wrap(SensorSource, "decode", lambda s, a: f"  decode {s.name}")
    _wrap(MavlinkOutput, "publish", lambda _, a: "    MAVLink ODOMETRY")
    _wrap(BoatRecorder, "estimate", lambda _, a: "    record /estimate (+ /pose, /tf)")
    _wrap(BoatRecorder, "raw", lambda _, a: "    record raw bytes")
    _wrap(BoatRecorder, "messages", lambda _, a: "    record views and batches")
    _wrap(BoatRecorder, "imu_batch", lambda _, a: "    record FOG frames")
    _wrap(BoatRecorder, "after_tick", lambda _, a: "    record batches out, chunk flush")
    _wrap(McapRecorder, "write", lambda _, a: "      MCAP write (every record)")


def main() -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("mcap", type=Path)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    cfg, events, span_s, sink, mav_cfg = core_replay_inputs(args.mcap)
    _instrument()
    best: tuple[int, dict[str, int], dict[str, int]] | None = None
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeat):
            _SPENT.clear()
            _CALLS.clear()
            rec = McapRecorder(Path(tmp) / "core.mcap", metadata={})
            mav = MavlinkOutput(mav_cfg, cfg.vehicle_id)
            core = build_core(cfg, rec, [mav])
            t0 = time.thread_time_ns()
            feed_events(core, events)
            total = time.thread_time_ns() - t0
            rec.close()
            mav.close()
            if best is None or total < best[0]:
                best = (total, dict(_SPENT), dict(_CALLS))
    sink.close()
    assert best is not None
    total, spent, calls = best
    print(f"the core alone: {100 * total / 1e9 / span_s:.2f} % of one core ({span_s:.1f} s)")
    print(f"{'part':42s}{'% of a core':>12s}{'calls/s':>10s}{'us/call':>10s}")
    for key in sorted(spent, key=lambda k: -spent[k]):
        share = 100 * spent[key] / 1e9 / span_s
        per_call_us = spent[key] / calls[key] / 1e3
        print(f"{key:42s}{share:12.2f}{calls[key] / span_s:10.1f}{per_call_us:10.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
