"""Post-analysis of MCAP logs: metrics.json, report.html with the figures, exports.

``analyze`` loads the logs (salvaging truncated ones), takes the reference (simulation
truth from a file, or the GNSS fixes in the logs with ``gps_as_truth``), scores every track
(ATE, RPE, covariance norms, NEES where truth is exact), compares each boat's CLSF estimate
with its single-boat EKF-SLAM estimate, draws the figures and writes the report.

Scores start at ``eval_start_ns`` (default: the log's ``gps_withheld_after_ns`` metadata,
so the error is measured while the estimator had no GNSS, else the start of the log).
"""

from __future__ import annotations

import html
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cslam_hil.analysis.export import write_g2o, write_tum
from cslam_hil.analysis.figures import write_figures
from cslam_hil.analysis.mcap_load import ProgressFn, load_logs
from cslam_hil.analysis.scoring import TrackScore, score_track
from cslam_hil.analysis.tracks import LogData, TruthData

__all__ = ["AnalysisResult", "analyze", "load_truth_file", "truth_from_gps"]


@dataclass(frozen=True)
class AnalysisResult:
    metrics: dict[str, Any]
    report_path: Path
    metrics_path: Path
    figures: list[Path]


def load_truth_file(path: Path) -> TruthData:
    """Read a ``cslam-hil-truth/1`` JSON document (written by the simulator)."""
    doc = json.loads(path.read_text())
    if doc.get("format") != "cslam-hil-truth/1":
        raise ValueError(f"{path}: not a cslam-hil-truth/1 document")
    traj = {}
    for name, v in doc["vehicles"].items():
        traj[name] = (
            np.asarray(v["t_ns"], dtype=np.int64),
            np.stack([np.asarray(v["x_m"], float), np.asarray(v["y_m"], float)], axis=1),
            np.asarray(v["yaw_rad"], float),
        )
    feats = doc.get("features", [])
    return TruthData(
        trajectories=traj,
        features_xy_m=np.asarray([(f["x_m"], f["y_m"]) for f in feats], float).reshape(-1, 2),
        feature_names=[str(f.get("name", f.get("id", ""))) for f in feats],
        source="simulation",
    )


def truth_from_gps(log: LogData) -> TruthData:
    traj = {}
    for v, g in log.gps.items():
        if len(g.t_ns) >= 2:
            traj[v] = (g.t_ns, g.xy_m, np.zeros(len(g.t_ns)))
    # Fixes come at 1-10 Hz; a longer gap is an outage, not covered by the reference.
    return TruthData(traj, np.zeros((0, 2)), [], "gps", max_gap_ns=2_100_000_000)


def _feature_errors(log: LogData, truth: TruthData | None, gate_m: float = 3.0) -> dict[str, Any]:
    out: dict[str, Any] = {"estimated": 0, "true": 0}
    if log.feature_maps:
        out["estimated"] = len(log.feature_maps[-1].xy_m)
    if truth is None or not len(truth.features_xy_m) or not log.feature_maps:
        return out
    est = log.feature_maps[-1].xy_m
    out["true"] = len(truth.features_xy_m)
    if not len(est):
        return out
    # Map accuracy: each true feature against its nearest estimate (within the gate); the
    # estimates that are nobody's nearest are extra (duplicates, clutter, other boats).
    d = np.hypot(
        truth.features_xy_m[:, None, 0] - est[None, :, 0],
        truth.features_xy_m[:, None, 1] - est[None, :, 1],
    )
    nearest = np.argmin(d, axis=1)
    best = d[np.arange(len(truth.features_xy_m)), nearest]
    found = best <= gate_m
    out["true_features_found"] = int(np.count_nonzero(found))
    out["rmse_m"] = float(np.sqrt(np.mean(best[found] ** 2))) if np.any(found) else None
    out["extra_estimates"] = int(len(est) - len(set(nearest[found].tolist())))
    out["per_feature_error_m"] = {
        truth.feature_names[k]: (float(best[k]) if found[k] else None)
        for k in range(len(truth.features_xy_m))
    }
    return out


def _consistency(log: LogData, t0_ns: int) -> dict[str, Any]:
    """Per boat, from its /health snapshots: how often and since when its NIS said the
    estimate was inconsistent, and the last reason given."""
    out: dict[str, Any] = {}
    for t, vehicle, bad, reason in sorted(log.consistency):
        d = out.setdefault(
            vehicle,
            {"health_samples": 0, "inconsistent_samples": 0, "first_inconsistent_s": None},
        )
        d["health_samples"] += 1
        if bad:
            d["inconsistent_samples"] += 1
            d["last_reason"] = reason
            if d["first_inconsistent_s"] is None:
                d["first_inconsistent_s"] = (t - t0_ns) * 1e-9
    return out


def _score_dict(s: TrackScore) -> dict[str, Any]:
    return {
        "samples": s.samples,
        "ate_rmse_m": s.ate_rmse_m,
        "ate_aligned_rmse_m": s.ate_aligned_rmse_m,
        "max_error_m": s.max_error_m,
        "mean_error_x_m": s.mean_error_x_m,
        "mean_error_y_m": s.mean_error_y_m,
        "rpe_rmse_m": s.rpe_rmse_m,
        "rpe_distance_m": s.rpe_distance_m,
        "mean_cov_norm_m2": s.mean_cov_norm_m2,
        "final_cov_norm_m2": s.final_cov_norm_m2,
        "mean_nees": s.mean_nees,
        "nees_in_95_fraction": s.nees_in_95_fraction,
    }


def _fmt(x: Any, nd: int = 3) -> str:
    if x is None:
        return "–"
    if isinstance(x, float):
        return f"{x:.{nd}f}" if math.isfinite(x) else "–"
    return html.escape(str(x))


def _html(metrics: dict[str, Any], figures: list[Path], out: Path) -> str:
    rows = []
    for v, d in metrics["vehicles"].items():
        for label, s in d.items():
            if not isinstance(s, dict):
                continue
            rows.append(
                "<tr>"
                + "".join(
                    f"<td>{c}</td>"
                    for c in (
                        html.escape(v),
                        html.escape(label),
                        _fmt(s["samples"]),
                        _fmt(s["ate_rmse_m"]),
                        _fmt(s["ate_aligned_rmse_m"]),
                        _fmt(s["max_error_m"]),
                        _fmt(s["rpe_rmse_m"]),
                        _fmt(s["mean_cov_norm_m2"], 4),
                        _fmt(s["mean_nees"], 2),
                    )
                )
                + "</tr>"
            )
    ratios = []
    for v, d in metrics["vehicles"].items():
        if "ate_ratio_clsf_over_single" in d:
            ratios.append(
                f"<li><b>{html.escape(v)}</b>: ATE CLSF/single = "
                f"{_fmt(d['ate_ratio_clsf_over_single'])}, mean covariance norm CLSF/single = "
                f"{_fmt(d['cov_norm_ratio_clsf_over_single'])}</li>"
            )
    imgs = "\n".join(
        f'<figure><img src="{html.escape(f.relative_to(out).as_posix())}" '
        f'style="max-width:100%"><figcaption>{html.escape(f.stem)}</figcaption></figure>'
        for f in figures
    )
    trunc = ""
    if metrics["truncated"]:
        trunc = (
            "<p><b>Truncated logs</b> (analysed up to the cut): "
            + ", ".join(html.escape(t) for t in metrics["truncated"])
            + "</p>"
        )
    feats = metrics["features"]
    consistency = "".join(
        f"<li><b>{html.escape(v)}</b>: inconsistent (NIS above its bound) in "
        f"{c['inconsistent_samples']} of {c['health_samples']} health snapshots"
        + (
            f", first at {_fmt(c['first_inconsistent_s'], 1)} s: "
            f"{html.escape(c.get('last_reason', ''))}"
            if c["inconsistent_samples"]
            else ""
        )
        + "</li>"
        for v, c in metrics["consistency"].items()
    )
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>cslam-hil report</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:auto}}
table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:3px 8px;text-align:right}}
</style></head><body>
<h1>cslam-hil post-analysis</h1>
<p>Logs: {html.escape(", ".join(metrics["logs"]))}<br>
Reference: <b>{html.escape(metrics["truth"])}</b>;
scored from t = {_fmt(metrics["eval_start_s"], 1)} s
(relative to the first sample); fusions: {metrics["fusions"]};
features estimated: {feats.get("estimated")}, true: {feats.get("true")}
(found {feats.get("true_features_found", "–")},
extra estimates {feats.get("extra_estimates", "–")}),
RMSE of each true feature's nearest estimate: {_fmt(feats.get("rmse_m"))} m.</p>
{trunc}
<h2>Estimate consistency at sea</h2><ul>{consistency or "<li>no health records</li>"}</ul>
<h2>CLSF against single-boat EKF-SLAM</h2><ul>{"".join(ratios) or "<li>no pair of tracks</li>"}</ul>
<h2>ATE / RPE</h2>
<table><tr><th>boat</th><th>estimator</th><th>samples</th><th>ATE RMSE (m)</th>
<th>ATE aligned (m)</th><th>max error (m)</th><th>RPE / {metrics["rpe_distance_m"]:g} m (m)</th>
<th>mean ‖P_xy‖₂ (m²)</th><th>mean NEES</th></tr>
{"".join(rows)}</table>
<p>ATE: RMS horizontal error at the estimate's times, no alignment (same ENU frame); aligned:
after the best 2D rigid fit. ‖P_xy‖₂ is the largest eigenvalue of the 2x2 position covariance.
NEES is shown only against exact truth (its mean is 2 for a consistent filter).</p>
<h2>Figures</h2>
{imgs}
</body></html>
"""


def analyze(
    logs: list[Path],
    out: Path,
    *,
    truth_file: Path | None = None,
    gps_as_truth: bool = False,
    eval_start_ns: int | None = None,
    progress: ProgressFn | None = None,
    exports: bool = True,
    features_file: Path | None = None,
) -> AnalysisResult:
    """Analyse ``logs`` into ``out``; ``features_file`` (a truth document) supplies the true
    features when the trajectories' reference is GNSS."""
    if truth_file is not None and gps_as_truth:
        raise ValueError("give either a truth file or gps_as_truth, not both")
    out.mkdir(parents=True, exist_ok=True)
    log = load_logs(logs, progress)
    truth: TruthData | None = None
    if truth_file is not None:
        truth = load_truth_file(truth_file)
    elif gps_as_truth:
        truth = truth_from_gps(log)
        if features_file is not None:
            known = load_truth_file(features_file)
            truth.features_xy_m = known.features_xy_m
            truth.feature_names = known.feature_names
    if eval_start_ns is None and "gps_withheld_after_ns" in log.metadata:
        eval_start_ns = int(log.metadata["gps_withheld_after_ns"])
    scores: dict[tuple[str, str], TrackScore] = {}
    if truth is not None:
        for key, tr in log.tracks.items():
            s = score_track(tr, truth, start_ns=eval_start_ns, with_nees=truth.source != "gps")
            if s is not None:
                scores[key] = s
    starts = [int(t.t_ns[0]) for t in log.tracks.values() if len(t)]
    t0 = min(starts) if starts else 0
    vehicles: dict[str, Any] = {}
    for v in log.vehicles():
        d: dict[str, Any] = {}
        for label in log.labels(v):
            s = scores.get((v, label))
            if s is not None:
                d[label] = _score_dict(s)
            else:
                tr = log.tracks[(v, label)]
                from cslam_hil.analysis.tracks import cov_norm_m2

                d[label] = {
                    "samples": len(tr),
                    "ate_rmse_m": None,
                    "ate_aligned_rmse_m": None,
                    "max_error_m": None,
                    "rpe_rmse_m": None,
                    "rpe_distance_m": 10.0,
                    "mean_cov_norm_m2": float(np.mean(cov_norm_m2(tr.P_xy_m2)))
                    if len(tr)
                    else None,
                    "final_cov_norm_m2": None,
                    "mean_nees": None,
                    "nees_in_95_fraction": None,
                    "mean_error_x_m": None,
                    "mean_error_y_m": None,
                }
        c, s_ = d.get("clsf"), d.get("single")
        if c and s_ and c["ate_rmse_m"] and s_["ate_rmse_m"]:
            d["ate_ratio_clsf_over_single"] = c["ate_rmse_m"] / s_["ate_rmse_m"]
        if c and s_ and c["mean_cov_norm_m2"] and s_["mean_cov_norm_m2"]:
            d["cov_norm_ratio_clsf_over_single"] = c["mean_cov_norm_m2"] / s_["mean_cov_norm_m2"]
        vehicles[v] = d
    figures = write_figures(log, truth, scores, out / "figures")
    metrics: dict[str, Any] = {
        "format": "cslam-hil-metrics/1",
        "logs": [str(p) for p in logs],
        "truncated": log.truncated_files,
        "messages_read": log.messages_read,
        "truth": truth.source if truth is not None else "none",
        "eval_start_ns": eval_start_ns,
        "eval_start_s": ((eval_start_ns - t0) * 1e-9 if eval_start_ns is not None else 0.0),
        "rpe_distance_m": 10.0,
        "fusions": len(log.fusion_times_ns),
        "features": _feature_errors(log, truth),
        "consistency": _consistency(log, t0),
        "vehicles": vehicles,
        "figures": [f.relative_to(out).as_posix() for f in figures],
    }
    if exports:
        (out / "tum").mkdir(exist_ok=True)
        (out / "g2o").mkdir(exist_ok=True)
        ex: dict[str, Any] = {}
        for (v, label), tr in sorted(log.tracks.items()):
            if not len(tr):
                continue
            tum = out / "tum" / f"{v}_{label}.tum"
            g2o = out / "g2o" / f"{v}_{label}.g2o"
            write_tum(tr, tum)
            nv, ne = write_g2o(tr, g2o)
            ex[f"{v}/{label}"] = {
                "tum": tum.relative_to(out).as_posix(),
                "g2o": g2o.relative_to(out).as_posix(),
                "g2o_vertices": nv,
                "g2o_edges": ne,
            }
        metrics["exports"] = ex
    metrics_path = out / "metrics.json"
    metrics_path.write_text(json.dumps(metrics, indent=2, sort_keys=True) + "\n")
    report_path = out / "report.html"
    report_path.write_text(_html(metrics, figures, out))
    return AnalysisResult(metrics, report_path, metrics_path, figures)
