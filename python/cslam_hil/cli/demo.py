"""``cslam-hil demo [--vehicles N] [--duration S] [--seed K] [--out DIR]``.

Runs the desk rig end to end: a seeded harbour simulation (two boats circling a barge, its
four corners, the moored safety boat and buoys as features); every sensor encoded as the real
device sends it (NMEA GGA/GST/RMC, HDT/ROT, RDI PD0, KVH binary, SICK CoLa-B) and written
through the emulators into ptys and TCP sockets; the real drivers read and decode them; each
boat is a daemon built from a generated configuration file (<out>/config/), running its
EKF-SLAM sub-map; the fusion node fuses the sub-maps periodically by CLSF (boats share this
process and an in-memory link); one MCAP per boat; each boat's log replayed without the link
as the single-boat baseline; then the post-analysis report. GNSS reaches the
estimators for the first minute only and is the reference afterwards.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "demo",
        help="run the emulated two-boat harbour rig end to end and write the report",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--vehicles", type=int, default=2, help="number of boats (default 2)")
    p.add_argument("--duration", type=float, default=300.0, help="mission seconds (300)")
    p.add_argument("--seed", type=int, default=1, help="random seed (1)")
    p.add_argument("--out", type=Path, default=Path("demo-out"), help="output dir (demo-out)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from cslam_hil.cli.progress import ProgressBar
    from cslam_hil.sim.demo import DemoOptions, run_demo

    try:
        opts = DemoOptions(vehicles=args.vehicles, duration_s=args.duration, seed=args.seed)
        bars: dict[str, ProgressBar] = {}

        def progress(stage: str, done: float, total: float) -> None:
            if args.quiet:
                return
            bar = bars.get(stage)
            if bar is None:
                for b in bars.values():
                    b.close()
                bars.clear()
                bar = bars[stage] = ProgressBar(f"{stage:>12}")
            note = f"t = {done / 1e9:.0f} / {total / 1e9:.0f} s" if stage == "running rig" else ""
            bar.update(done, total, note)

        result = run_demo(args.out, opts, progress)
        for b in bars.values():
            b.close()
    except ValueError as exc:
        print(f"demo: {exc}", file=sys.stderr)
        return 2
    m = result.metrics
    print()
    print(
        f"cslam-hil demo: {opts.vehicles} boats, {opts.duration_s:.0f} s, seed {opts.seed}; "
        f"GNSS withheld after {opts.gps_withheld_after_s:.0f} s and used as the reference"
    )
    print(
        f"{'boat':<8}{'ATE CLSF':>10}{'ATE single':>12}{'ratio':>7}"
        f"{'cov CLSF':>11}{'cov single':>12}{'ratio':>7}   (m, m^2; vs sim truth: CLSF/single)"
    )
    for v, d in m["vehicles"].items():
        c, s = d.get("clsf", {}), d.get("single", {})
        st = m.get("vehicles_vs_simulation_truth", {}).get(v, {})
        sim = ""
        if "clsf" in st and "single" in st:
            sim = f"   {st['clsf']['ate_rmse_m']:.3f} / {st['single']['ate_rmse_m']:.3f} m"
        print(
            f"{v:<8}{c.get('ate_rmse_m') or float('nan'):>10.3f}"
            f"{s.get('ate_rmse_m') or float('nan'):>12.3f}"
            f"{d.get('ate_ratio_clsf_over_single', float('nan')):>7.2f}"
            f"{c.get('mean_cov_norm_m2') or float('nan'):>11.3f}"
            f"{s.get('mean_cov_norm_m2') or float('nan'):>12.3f}"
            f"{d.get('cov_norm_ratio_clsf_over_single', float('nan')):>7.2f}{sim}"
        )
    feats = m["features"]
    print(
        f"fusions: {result.fusions}; global map: {feats.get('estimated')} features, "
        f"{feats.get('true_features_found')} of the {feats.get('true')} true ones found "
        f"(RMSE {feats.get('rmse_m', float('nan')):.2f} m), "
        f"{feats.get('extra_estimates')} extra (duplicates, hull points, clutter)"
    )
    t = result.timings_s
    print(
        f"time: simulate {t['simulate_s']:.1f} s, rig {t['rig_s']:.1f} s, single-boat "
        f"re-runs {t['single_s']:.1f} s, analysis {t['analyze_s']:.1f} s"
    )
    print(f"configs: {', '.join(str(p) for p in result.configs)}")
    print(f"MCAP (boat daemons, CLSF): {', '.join(str(p) for p in result.mcaps)}")
    print(f"MCAP (single-boat re-runs): {', '.join(str(p) for p in result.single_mcaps)}")
    print(f"MCAP (fusion node): {result.fusion_mcap}")
    print(f"report: {result.report_path}")
    return 0
