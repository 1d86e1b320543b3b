"""Cross-fitting on MRCLAM: the noise model (and the odometry lead) fitted on one shared
dataset, evaluated on the other, beside the model fitted on the same data.

    .venv/bin/python bench/bench_crossfit.py [--data DIR] [--modes ekf,centralized,clsf]
                                             [--json]

Two datasets (Dataset 6 raw and Dataset 1 resampled in DIR, default ../shared/data/mrclam),
each fitted alone with ``cslam_hil.eval.noise_fit.fit_noise`` (the method of the project's
pooled ``MRCLAM_NOISE``, unrounded). Every mode then runs on each dataset with the fit of
the same dataset, of the other one and the pooled default. A model that only works where it
was fitted shows up as a gap between the "same" and "other" columns.

The gates are not fitted: they are chi-square quantiles chosen a priori (0.99 for a
sighting, 0.99999 for a fusion pair), the same for every dataset, so the fit cannot tune
them. Takes several minutes (up to 18 full runs); not a test.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from cslam_hil.datasets.mrclam import MrclamDataset, load_mrclam
from cslam_hil.eval.mrclam import evaluate
from cslam_hil.eval.noise_fit import fit_noise
from cslam_hil.eval.types import MRCLAM_NOISE, EvalSettings, NoiseParameters

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "mrclam"
DATASETS = {"D6": "MRCLAM_Dataset6", "D1": "MRCLAM_Dataset1_resampled50Hz"}
ROBOTS = (1, 2, 3, 4, 5)


def _row(report: dict[str, Any]) -> dict[str, float]:
    robots = report["robots"].values()
    return {
        "team_ate_m": report["team_ate_rmse_m"],
        "worst_robot_ate_m": max(f["ate_rmse_m"] for f in robots),
        "least_within_3_sigma": min(f["share_within_3_sigma"] for f in robots),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--modes", default="ekf,centralized,clsf")
    parser.add_argument("--fits", default="same,other,pooled", help="columns to run")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    data: dict[str, MrclamDataset] = {
        k: load_mrclam(args.data / name, ROBOTS) for k, name in DATASETS.items()
    }
    models: dict[str, NoiseParameters] = {
        k: fit_noise([d]).noise_parameters(f"fitted on {k} alone") for k, d in data.items()
    }
    rows: list[dict[str, Any]] = []
    for target, dataset in data.items():
        other = next(k for k in data if k != target)
        columns = {"same": target, "other": other, "pooled": "pooled"}
        for fit_on in (columns[c] for c in args.fits.split(",")):
            noise = MRCLAM_NOISE if fit_on == "pooled" else models[fit_on]
            for mode in args.modes.split(","):
                report = evaluate(dataset, ROBOTS, mode, EvalSettings(noise=noise))
                rows.append({"eval_on": target, "fit_on": fit_on, "mode": mode} | _row(report))
                print(json.dumps(rows[-1]), file=sys.stderr, flush=True)  # progress
    if args.json:
        fits = {k: m.as_dict() for k, m in models.items()}
        print(json.dumps({"fits": fits, "rows": rows}, indent=2))
        return 0
    for k, m in models.items():
        print(
            f"fit on {k}: v {m.velocity_noise_density_mps_rthz:.4f} m/sqrt(s), yaw "
            f"{m.yaw_rate_noise_density_radps_rthz:.4f} rad/sqrt(s), range {m.range_sd_m:.3f} "
            f"m, bearing {m.bearing_sd_rad:.4f} rad, lead {m.odometry_delay_s:.2f} s"
        )
    names = {"same": "fit on same", "other": "fit on other", "pooled": "pooled default"}
    heads = [names[k] for k in args.fits.split(",")]
    print("| eval on | mode | " + " | ".join(heads) + " |")
    print("|---|---|" + "---|" * len(heads))
    for target in data:
        for mode in args.modes.split(","):
            cells = []
            for kind in args.fits.split(","):
                fit_on = {
                    "same": target,
                    "other": next(k for k in data if k != target),
                    "pooled": "pooled",
                }[kind]
                r = next(
                    x
                    for x in rows
                    if x["eval_on"] == target and x["fit_on"] == fit_on and x["mode"] == mode
                )
                cells.append(
                    f"{r['team_ate_m']:.3f} m (worst {r['worst_robot_ate_m']:.2f}, "
                    f">= {100 * r['least_within_3_sigma']:.0f} % in 3 sigma)"
                )
            print(f"| {target} | {mode} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
