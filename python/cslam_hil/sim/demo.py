"""The whole rig in one call: simulate, encode, emulate, run the boat daemons, fuse, log,
re-run each boat alone, report.

1. The scenario is simulated and every sensor encoded as its device sends it.
2. Each sensor gets an emulator (pty or TCP server); each boat gets a configuration file
   naming those endpoints (``<out>/config/<boat>.toml``) and a daemon built from it
   (:class:`~cslam_hil.runtime.daemon.Daemon`, as ``cslam-hil run`` builds it), recording
   ``<out>/<boat>.mcap``. The rig drives them in lock step; the fusion node fuses their
   sub-maps every ``fusion_period_s`` over an in-memory link and records ``fusion.mcap``.
3. The baseline, single-boat EKF-SLAM on the same data: each boat's log is replayed
   (``cslam-hil replay``'s code) without the link's events into ``<boat>_single.mcap``: the
   same bytes through the same drivers and filter, one sub-map for the whole mission.
4. The analysis of all the logs (``cslam-hil analyze``'s code) with GNSS as the reference
   after it was withheld, plus the scores against the simulation's exact truth.

Used by ``cslam-hil demo`` and by the end-to-end test. Returns the paths written and the
metrics; prints nothing (the command does).
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cslam_drivers.transport.base import ByteStream
from cslam_hil.analysis import analyze
from cslam_hil.analysis.mcap_load import load_logs
from cslam_hil.analysis.report import load_truth_file
from cslam_hil.analysis.scoring import score_track
from cslam_hil.config import load_config
from cslam_hil.recording.writer import McapRecorder
from cslam_hil.runtime.daemon import Daemon
from cslam_hil.runtime.fusion_node import FusionNode, FusionNodeOptions
from cslam_hil.runtime.replay import replay
from cslam_hil.runtime.wiring import build_transport
from cslam_hil.sim.boat_configs import boat_config, write_boat_config
from cslam_hil.sim.rig import CountedStream, FleetRun, SimClock, open_endpoints, run_lockstep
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
    gps_withheld_after_s: float = 60.0  # GNSS and heading reach the filters until then
    fusion_period_s: float = 5.0  # CLSF fuses all boats' sub-maps this often
    sensors: tuple[str, ...] = ("gps", "compass", "dvl", "fog", "laser")

    def validate(self) -> None:
        if self.vehicles < 1:
            raise ValueError("vehicles must be >= 1")
        if not self.duration_s > 0 or not self.step_ms > 0 or not self.fusion_period_s > 0:
            raise ValueError("duration_s, step_ms and fusion_period_s must be > 0")
        if self.gps_withheld_after_s < 0:
            raise ValueError("gps_withheld_after_s must be >= 0")


@dataclass(frozen=True)
class DemoResult:
    mcaps: list[Path]  # the boats' live logs (CLSF)
    single_mcaps: list[Path]  # their single-boat re-runs
    fusion_mcap: Path
    configs: list[Path]
    truth_path: Path
    report_path: Path
    metrics_path: Path
    metrics: dict[str, Any]
    fusions: int
    counts: dict[str, dict[str, Any]]
    timings_s: dict[str, float]


def run_demo(out: Path, options: DemoOptions, progress: ProgressFn | None = None) -> DemoResult:
    options.validate()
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
    withheld_ns = start_utc + int(options.gps_withheld_after_s * 1e9)
    names = [v.name for v in scenario.vehicles]
    meta = {
        "gps_withheld_after_ns": str(withheld_ns),
        "seed": str(options.seed),
        "source": "cslam-hil demo (simulated harbour, emulated sensors, boat daemons)",
    }
    mcaps = [out / f"{n}.mcap" for n in names]
    configs = [out / "config" / f"{n}.toml" for n in names]
    fusion_mcap = out / "fusion.mcap"
    clock = SimClock(start_utc)
    end_ns = int(options.duration_s * 1e9)
    t1 = time.monotonic()

    async def drive() -> FleetRun:
        endpoints = await open_endpoints(streams)
        daemons: dict[str, Daemon] = {}
        node_rec = McapRecorder(
            fusion_mcap,
            metadata={
                **meta,
                "vehicle": "fusion-node",
                "origin_lat_deg": repr(scenario.ltp.lat_deg),
                "origin_lon_deg": repr(scenario.ltp.lon_deg),
            },
        )
        try:
            for i, name in enumerate(names):
                eps = {ep.stream.sensor: ep for ep in endpoints if ep.vehicle == name}
                text = boat_config(
                    i + 1, name, scenario.ltp, eps, options.gps_withheld_after_s, out
                )
                cfg = load_config(write_boat_config(configs[i], text))
                transports: dict[str, ByteStream] = {
                    s: CountedStream(build_transport(s, sc)) for s, sc in cfg.sensors.items()
                }
                daemons[name] = Daemon(
                    cfg,
                    clock=clock,
                    mcap_path=mcaps[i],
                    transports=transports,
                    metadata={**meta, "label": "clsf"},
                )
            node = FusionNode(
                {n: daemons[n].cfg.vehicle_id for n in names},
                FusionNodeOptions(
                    period_s=options.fusion_period_s, first_s=options.gps_withheld_after_s
                ),
                node_rec,
            )

            def step_progress(t: int, total: int) -> None:
                if progress:
                    progress("running rig", t, total)

            run = await run_lockstep(
                daemons, endpoints, clock, end_ns, node, int(options.step_ms * 1e6), step_progress
            )
            run.counts = {n: _counts(d) for n, d in daemons.items()}
            return run
        finally:
            node_rec.close()

    run = asyncio.run(drive())
    timings["rig_s"] = time.monotonic() - t1
    t_single = time.monotonic()
    single_mcaps = []
    for k, (name, path) in enumerate(zip(names, mcaps, strict=True)):
        if progress:
            progress("single-boat re-runs", k, len(names))
        single = out / f"{name}_single.mcap"
        replay(path, single, apply_link=False, metadata={"label": "single"})
        single_mcaps.append(single)
    if progress:
        progress("single-boat re-runs", len(names), len(names))
    timings["single_s"] = time.monotonic() - t_single
    all_logs = [*mcaps, *single_mcaps, fusion_mcap]
    t2 = time.monotonic()
    if progress:
        progress("analysing", 0, 1)
    result = analyze(all_logs, out / "report", gps_as_truth=True, features_file=truth_path)
    metrics = result.metrics
    # The same tracks against the simulation's exact truth (the GNSS reference has its own
    # error of about a metre), with NEES.
    truth = load_truth_file(truth_path)
    log = load_logs(all_logs)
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
    metrics["fusion_events"] = run.node.events if run.node is not None else []
    metrics["rig"] = {
        "duration_s": options.duration_s,
        "seed": options.seed,
        "vehicles": options.vehicles,
        "gps_withheld_after_s": options.gps_withheld_after_s,
        "fusion_period_s": options.fusion_period_s,
        "configs": [str(c) for c in configs],
        "counts": run.counts,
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
        single_mcaps=single_mcaps,
        fusion_mcap=fusion_mcap,
        configs=configs,
        truth_path=truth_path,
        report_path=result.report_path,
        metrics_path=result.metrics_path,
        metrics=metrics,
        fusions=run.fusions,
        counts=run.counts,
        timings_s=timings,
    )


def _counts(d: Daemon) -> dict[str, Any]:
    """What a boat's daemon did: the estimator's outcome counters and the drivers' health."""
    core = d.core
    return {
        "estimator": {
            k: dict(sorted(v.items())) for k, v in core.estimator.counters.by_kind.items()
        },
        "submaps_closed": core.stats.submaps_closed,
        "publishes": core.stats.publishes,
        "reorder": dataclasses.asdict(core.reorder.stats),
    }
