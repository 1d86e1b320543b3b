"""``cslam-hil eval``: run the estimators on recorded datasets and score them.

  cslam-hil eval mrclam DIR --robots 1,2,3,4,5 \\
      --mode deadreckoning|ekf|clsf|centralized|smoother [--each-alone] [--robot-sightings] \\
      [--association known|unknown] [--odometry-delay-s S] [--estimate-odometry-scale] \\
      [--recover-after-gated-scans N] [--figures DIR] --json
  cslam-hil eval victoria-park DIR [--association unknown|known] --json
  cslam-hil eval relations TRAJECTORY RELATIONS [--tolerance-s S] [--json]

``mrclam`` runs each listed robot of a UTIAS MRCLAM directory (raw or resampled layout)
from its ground-truth start and scores it against Vicon; ``victoria-park`` runs dead
reckoning and EKF-SLAM with unknown association on the Victoria Park files and scores both
against GPS after a 2D rigid alignment. ``relations`` scores a TUM trajectory (for example
``graph-slam``'s ``trajectory_scans.tum``) against a relations file with the metric of
Kümmerle et al. (2009): mean and standard deviation of the translational error (norm of the
translation difference of each relative motion) and of the rotational error, poses matched
to the relations' times by the nearest within the tolerance. Each prints one JSON object
(``--json``) or a table.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from cslam_hil.eval.mrclam_modes import MODES


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "eval",
        help="evaluate the estimators on MRCLAM or Victoria Park, or a trajectory on relations",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    datasets = parser.add_subparsers(dest="dataset", metavar="DATASET", required=True)

    mrclam = datasets.add_parser("mrclam", help="UTIAS MRCLAM, each robot against Vicon")
    mrclam.add_argument("dir", help="dataset directory (raw MRCLAM_DatasetN or resampled)")
    mrclam.add_argument(
        "--robots", default="1,2,3,4,5", help="comma-separated robot numbers (default: all)"
    )
    mrclam.add_argument("--mode", choices=sorted(MODES), default="ekf")
    mrclam.add_argument("--association", choices=("known", "unknown"), default="known")
    mrclam.add_argument(
        "--odometry-delay-s",
        type=float,
        default=None,
        help="lead of the commanded odometry, applied by the filters (default: the noise "
        "model's, fitted once on the shared datasets: 0.15)",
    )
    mrclam.add_argument(
        "--estimate-odometry-scale",
        action="store_true",
        help="let the filter estimate the odometry scale factors (EKF option, off by default)",
    )
    mrclam.add_argument(
        "--fuse-every",
        type=float,
        default=0.0,
        metavar="SECONDS",
        help="clsf: fuse the robots' sub-maps this often (default: the mode's, 2 s)",
    )
    mrclam.add_argument(
        "--robot-sightings",
        action="store_true",
        help="clsf/centralized/smoother: use the robots' range-bearing sightings of each other",
    )
    mrclam.add_argument(
        "--each-alone",
        action="store_true",
        help="smoother: one problem per robot instead of one for all the listed robots",
    )
    mrclam.add_argument(
        "--recover-after-gated-scans",
        type=int,
        default=5,
        metavar="N",
        help="inflate the pose covariance after N consecutive scans with every sighting "
        "gated (a lost pose); 0 runs the plain filter (default: 5)",
    )
    mrclam.add_argument(
        "--figures",
        metavar="DIR",
        help="write each robot's consistency figure (error against its own 3 sigma, NIS "
        "over time against its bounds) into DIR",
    )
    mrclam.add_argument("--json", action="store_true", help="print one JSON object")
    mrclam.set_defaults(func=run_mrclam)

    victoria = datasets.add_parser("victoria-park", help="Victoria Park, against GPS")
    victoria.add_argument("dir", help="directory with aa3_dr.mat, aa3_gpsx.mat, gtsam graph")
    victoria.add_argument(
        "--no-ekf", action="store_true", help="dead reckoning only (no C++ filter needed)"
    )
    victoria.add_argument(
        "--association",
        choices=("unknown", "known"),
        default="unknown",
        help="unknown: JCBB (the evaluation); known: the file's tree ids (a diagnostic)",
    )
    victoria.add_argument("--json", action="store_true", help="print one JSON object")
    victoria.set_defaults(func=run_victoria_park)

    relations = datasets.add_parser(
        "relations", help="a TUM trajectory against a relations file (Kuemmerle et al. 2009)"
    )
    relations.add_argument("trajectory", help="TUM file: t x y z qx qy qz qw")
    relations.add_argument("relations", help="relations file: t1 t2 dx dy dz droll dpitch dyaw")
    relations.add_argument(
        "--tolerance-s",
        type=float,
        default=0.01,
        help="largest time difference between a relation's time and its pose (default 0.01)",
    )
    relations.add_argument("--json", action="store_true", help="print one JSON object")
    relations.set_defaults(func=run_relations)


def _robots(text: str) -> tuple[int, ...]:
    try:
        robots = tuple(int(r) for r in text.split(",") if r.strip())
    except ValueError as exc:
        raise SystemExit(f"--robots: expected numbers like 1,2,3, got {text!r}") from exc
    if not robots or any(r not in (1, 2, 3, 4, 5) for r in robots):
        raise SystemExit(f"--robots: robot numbers are 1..5, got {text!r}")
    return robots


def _clean(value: Any) -> Any:
    """JSON has no NaN: non-finite numbers become null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return value


def run_mrclam(args: argparse.Namespace) -> int:
    from cslam_hil.datasets.mrclam import load_mrclam
    from cslam_hil.eval.mrclam import evaluate_with_diagnoses
    from cslam_hil.eval.types import EvalSettings

    robots = _robots(args.robots)
    try:
        dataset = load_mrclam(args.dir, robots)
    except (FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}")
        return 2
    settings = EvalSettings(
        association=args.association,
        odometry_delay_s=args.odometry_delay_s,
        estimate_odometry_scale=args.estimate_odometry_scale,
        fuse_every_s=args.fuse_every,
        robot_sightings=args.robot_sightings,
        each_alone=args.each_alone,
        recover_after_gated_scans=args.recover_after_gated_scans,
    )
    raw, diagnoses = evaluate_with_diagnoses(dataset, robots, args.mode, settings)
    report = _clean(raw)
    if args.figures:
        from pathlib import Path

        from cslam_hil.eval.diagnostics_figures import write_diagnosis_figures

        title = f"{Path(args.dir).name} {args.mode}"
        report["figures"] = [
            str(p) for p in write_diagnosis_figures(diagnoses, Path(args.figures), title)
        ]
    if args.json:
        from cslam_hil.cli.jsonl import report_json

        print(report_json(report))
        return 0
    print(f"{report['dataset']}  mode={report['mode']}  association={report['association']}")
    header = ("robot", "ATE [m]", "max [m]", "map [m]", "NEES", "acc", "rej")
    widths = (5, 8, 8, 8, 7, 6, 6)
    print(" ".join(f"{h:>{w}}" for h, w in zip(header, widths, strict=True)))
    for robot, f in report["robots"].items():
        print(
            f"{robot:>5} {f['ate_rmse_m']:8.3f} {f['max_error_m']:8.3f} "
            f"{_fmt(f['landmark_rmse_m'])} {_fmt(f['mean_nees'], 7, 2)} "
            f"{f['updates_accepted']:6d} {f['updates_rejected']:6d}"
        )
    print(f"team ATE RMSE: {report['team_ate_rmse_m']:.3f} m")
    for robot, f in report["robots"].items():
        if f.get("share_within_3_sigma") is not None:
            first = f["first_sustained_beyond_3_sigma_s"]
            since = "never" if first is None else f"from {first:.1f} s"
            print(
                f"robot {robot}: {100 * f['share_within_3_sigma']:.0f} % within 3 sigma, "
                f"beyond it for 5 s {since}; NIS windows above/below bounds "
                f"{f.get('nis_windows_above_bound', '-')}/{f.get('nis_windows_below_bound', '-')}"
                f" of {f.get('nis_windows', '-')}"
            )
    for path in report.get("figures", []):
        print(f"figure: {path}")
    return 0


def run_victoria_park(args: argparse.Namespace) -> int:
    from cslam_hil.datasets.victoria_park import load_victoria_park
    from cslam_hil.eval.victoria_park import VictoriaParkRun, dead_reckoning, evaluate_victoria_park

    try:
        dataset = load_victoria_park(args.dir)
    except (FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}")
        return 2
    runs: dict[str, VictoriaParkRun] = {"deadreckoning": dead_reckoning(dataset)}
    if not args.no_ekf:
        from cslam_hil.eval.victoria_park_ekf import run_ekf

        runs["ekf"] = run_ekf(dataset, known_association=args.association == "known")
    report = _clean(evaluate_victoria_park(dataset, runs))
    if args.json:
        from cslam_hil.cli.jsonl import report_json

        print(report_json(report))
        return 0
    print(report["dataset"])
    for name, figures in report["methods"].items():
        print(
            f"{name:>14}: RMS {figures['rms_error_vs_gps_m']:7.2f} m, "
            f"max {figures['max_error_vs_gps_m']:7.2f} m over {figures['gps_fixes_scored']} fixes"
        )
    return 0


def run_relations(args: argparse.Namespace) -> int:
    from cslam_hil.analysis.export import read_tum
    from cslam_hil.graphslam.relations import evaluate_relations, read_relations

    try:
        times, poses = read_tum(args.trajectory)
        rel = read_relations(args.relations)
        errors = evaluate_relations(times, poses, rel, args.tolerance_s)
    except (OSError, ValueError) as exc:
        print(f"error: {exc}")
        return 2
    report = _clean(
        {"trajectory": args.trajectory, "relations_file": args.relations, **errors.summary()}
    )
    if args.json:
        from cslam_hil.cli.jsonl import report_json

        print(report_json(report))
        return 0 if errors.num_matched else 1
    print(
        f"{report['matched']} of {report['relations']} relations matched "
        f"(poses within {report['tolerance_s']} s of both times; {len(times)} poses)"
    )
    if not errors.num_matched:
        print("no relation matched: nothing to score (times on another clock?)")
        return 1
    print(
        f"translational error: {report['translation_mean_m']:.3f} +- "
        f"{report['translation_std_m']:.3f} m   "
        f"(squared {report['translation_squared_mean_m2']:.4f} +- "
        f"{report['translation_squared_std_m2']:.4f} m^2)"
    )
    print(
        f"rotational error:    {report['rotation_mean_deg']:.3f} +- "
        f"{report['rotation_std_deg']:.3f} deg "
        f"(squared {report['rotation_squared_mean_deg2']:.3f} +- "
        f"{report['rotation_squared_std_deg2']:.3f} deg^2)"
    )
    return 0


def _fmt(value: float | None, width: int = 8, digits: int = 3) -> str:
    return f"{'-':>{width}}" if value is None else f"{value:{width}.{digits}f}"
