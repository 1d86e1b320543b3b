"""The whole rig in one call: simulate, encode, emulate, drive, estimate, fuse, log, report.

Used by ``cslam-hil demo`` and by the end-to-end test. Returns the paths written and the
metrics; prints nothing (the command does).
"""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cslam_hil.analysis import analyze
from cslam_hil.analysis.mcap_load import load_logs
from cslam_hil.analysis.report import load_truth_file
from cslam_hil.analysis.scoring import score_track
from cslam_hil.recording.writer import McapRecorder
from cslam_hil.sim.fleet import Fleet, FleetOptions
from cslam_hil.sim.rig import SimClock, run_lockstep
from cslam_hil.sim.scenario import ScenarioOptions, build_scenario, write_truth
from cslam_hil.sim.wire import sensor_streams

__all__ = ["DemoOptions", "DemoResult", "run_demo"]

ProgressFn = Callable[[str, float, float], None]


@dataclass(frozen=True)
class DemoOptions:
    vehicles: int = 2
    duration_s: float = 300.0
    seed: int = 1
    step_ms: float = 20.0  # rig lock-step: arrival stamps are quantized to this
    fleet: FleetOptions = field(default_factory=FleetOptions)
    sensors: tuple[str, ...] = ("gps", "compass", "dvl", "fog", "laser")


@dataclass(frozen=True)
class DemoResult:
    mcaps: list[Path]
    truth_path: Path
    report_path: Path
    metrics_path: Path
    metrics: dict[str, Any]
    fusions: int
    counts: dict[str, dict[str, int]]
    timings_s: dict[str, float]


def run_demo(out: Path, options: DemoOptions, progress: ProgressFn | None = None) -> DemoResult:
    timings: dict[str, float] = {}
    t0 = time.monotonic()
    out.mkdir(parents=True, exist_ok=True)
    sopts = ScenarioOptions(
        n_vehicles=options.vehicles, duration_s=options.duration_s, seed=options.seed
    )
    if progress:
        progress("simulating", 0, 1)
    scenario = build_scenario(sopts)
    timings["simulate_s"] = time.monotonic() - t0
    start_utc = sopts.start_utc_ns
    streams = {v.name: sensor_streams(v, start_utc, options.sensors) for v in scenario.vehicles}
    truth_path = out / "truth.json"
    write_truth(scenario, truth_path)
    withheld_ns = start_utc + int(options.fleet.gps_withheld_after_s * 1e9)
    recorders = {
        v.name: McapRecorder(
            out / f"{v.name}.mcap",
            metadata={
                "vehicle": v.name,
                "origin_lat_deg": repr(scenario.ltp.lat0_deg),
                "origin_lon_deg": repr(scenario.ltp.lon0_deg),
                "gps_withheld_after_ns": str(withheld_ns),
                "seed": str(options.seed),
                "source": "cslam-hil demo (simulated harbour, emulated sensors, real drivers)",
            },
        )
        for v in scenario.vehicles
    }
    fleet = Fleet(
        [v.name for v in scenario.vehicles], scenario.ltp, options.fleet, recorders, start_utc
    )
    clock = SimClock(start_utc)
    end_ns = int(options.duration_s * 1e9)
    t1 = time.monotonic()

    async def drive() -> None:
        def step_progress(t: int, total: int) -> None:
            if progress:
                progress("running rig", t, total)

        async for step in run_lockstep(
            streams, clock, end_ns, int(options.step_ms * 1e6), step_progress
        ):
            for vehicle, raws in step.raw.items():
                for sensor, utc, data in raws:
                    fleet.record_raw(vehicle, sensor, utc, data)
            for vehicle, msgs in step.messages.items():
                for m in msgs:
                    fleet.handle(vehicle, m)
            fleet.advance(step.t_ns)
            for rec in recorders.values():
                rec.maybe_flush(step.t_ns)

    try:
        asyncio.run(drive())
    finally:
        for rec in recorders.values():
            rec.close()
    timings["rig_s"] = time.monotonic() - t1
    mcaps = [out / f"{v.name}.mcap" for v in scenario.vehicles]
    t2 = time.monotonic()
    if progress:
        progress("analysing", 0, 1)
    result = analyze(mcaps, out / "report", gps_as_truth=True, features_file=truth_path)
    metrics = result.metrics
    # The same tracks against the simulation's exact truth (the GNSS reference has its own
    # error of about a metre), with NEES.
    truth = load_truth_file(truth_path)
    log = load_logs(mcaps)
    sim_scores: dict[str, Any] = {}
    for (v, label), tr in log.tracks.items():
        s = score_track(tr, truth, start_ns=withheld_ns)
        if s is not None:
            sim_scores.setdefault(v, {})[label] = {
                "ate_rmse_m": s.ate_rmse_m,
                "max_error_m": s.max_error_m,
                "mean_cov_norm_m2": s.mean_cov_norm_m2,
                "mean_nees": s.mean_nees,
            }
    metrics["vehicles_vs_simulation_truth"] = sim_scores
    metrics["fusion_events"] = fleet.fusions
    metrics["rig"] = {
        "duration_s": options.duration_s,
        "seed": options.seed,
        "vehicles": options.vehicles,
        "gps_withheld_after_s": options.fleet.gps_withheld_after_s,
        "fusion_period_s": options.fleet.fusion_period_s,
        "counts": {b.name: dict(sorted(b.counts.items())) for b in fleet.boats.values()},
        "sensors": {
            v: {
                s.sensor: {"format": s.format, "transport": s.transport, "bytes": s.total_bytes}
                for s in ss
            }
            for v, ss in streams.items()
        },
    }
    result.metrics_path.write_text(json.dumps(metrics, indent=2, sort_keys=True) + "\n")
    timings["analyze_s"] = time.monotonic() - t2
    return DemoResult(
        mcaps=mcaps,
        truth_path=truth_path,
        report_path=result.report_path,
        metrics_path=result.metrics_path,
        metrics=metrics,
        fusions=len(fleet.fusions),
        counts={b.name: dict(b.counts) for b in fleet.boats.values()},
        timings_s=timings,
    )
