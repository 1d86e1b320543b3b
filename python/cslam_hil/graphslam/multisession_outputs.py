"""What ``cslam-hil graph-slam LOG1 LOG2 ...`` (or ``--split N``) writes from a
:class:`~cslam_hil.graphslam.multisession.MultiSessionResult`.

- ``session_<i>/``: each session's outputs as a single session writes them
  (:func:`~cslam_hil.graphslam.outputs.write_outputs`), its poses in its component's frame;
- ``component_<c>/`` for every component of more than one session (``c`` its lowest
  session): the joined trajectory (every session's keyframes and scans, session after
  session), the joint graph (g2o, nodes numbered session after session, the inter-session
  closures as loop edges), and ``map.png`` with occupied cells coloured by the session that
  saw them most;
- ``inter_closures.csv``: every inter-session closure attempt, its verified transform and,
  for those believed and joined, the same transform in the optimized joint graph;
- ``summary.json``: per session its summary, the components, the join events, the
  retrieval and verification counts and the per-keyframe time.
"""

from __future__ import annotations

import csv
import json
import math
from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from cslam_hil.analysis.export import write_tum_poses
from cslam_hil.graphslam.multisession import MultiSessionResult
from cslam_hil.graphslam.outputs import (
    OCCUPIED_P,
    GridOptions,
    occupancy_grid,
    reason_kind,
    scan_poses,
    summary,
    write_graph_g2o,
    write_outputs,
)
from cslam_hil.graphslam.result import GraphSlamResult
from cslam_hil.graphslam.sources import LaserLog

__all__ = ["joined_result", "multi_session_summary", "write_multi_session_outputs"]

FloatArray = npt.NDArray[np.float64]

# Session colours (RGB in [0, 1]); a ninth session reuses the first.
_COLOURS = np.array(
    [
        [0.84, 0.15, 0.16],
        [0.12, 0.47, 0.71],
        [0.17, 0.63, 0.17],
        [0.58, 0.40, 0.74],
        [1.00, 0.50, 0.05],
        [0.55, 0.34, 0.29],
        [0.89, 0.47, 0.76],
        [0.09, 0.75, 0.81],
    ]
)


def joined_result(result: MultiSessionResult, component: int) -> tuple[GraphSlamResult, LaserLog]:
    """One component as one graph: keyframes, records and edges session after session, the
    inter-session closures added as loop edges."""
    members = result.components()[component]
    offset: dict[int, int] = {}
    n = 0
    for s in members:
        offset[s] = n
        n += result.sessions[s].num_keyframes
    parts = [result.sessions[s] for s in members]
    edges = [replace(e, from_kf=e.from_kf + offset[s], to_kf=e.to_kf + offset[s])
             for s in members for e in result.sessions[s].edges]  # fmt: skip
    for a, b, e in result.joint_edges.get(component, []):
        edges.append(replace(e, from_kf=e.from_kf + offset[a], to_kf=e.to_kf + offset[b]))
    record_kf = []
    for s in members:
        rk = result.sessions[s].record_keyframe
        assert rk is not None
        record_kf.append(np.where(rk >= 0, rk + offset[s], -1))
    rec_offset = 0
    rec_index = []
    for s in members:
        rec_index.append(result.sessions[s].keyframe_record_index + rec_offset)
        rec_offset += len(result.logs[s].records)
    joined = GraphSlamResult(
        keyframe_times_s=np.concatenate([p.keyframe_times_s for p in parts]),
        keyframe_record_index=np.concatenate(rec_index),
        poses=np.concatenate([p.poses for p in parts]),
        odometry_poses=np.concatenate([p.odometry_poses for p in parts]),
        keyframe_points=[pts for p in parts for pts in p.keyframe_points],
        edges=edges,
        closures=[],
        runtime_s=result.runtime_s,
        log_duration_s=sum(p.log_duration_s for p in parts),
        record_keyframe=np.concatenate(record_kf),
        record_offsets=np.concatenate(
            [p.record_offsets for p in parts if p.record_offsets is not None]
        ),
    )
    first = result.logs[members[0]]
    log = replace(first, records=[r for s in members for r in result.logs[s].records], issues=[])
    return joined, log


def _session_map(
    joined: GraphSlamResult, log: LaserLog, sessions: list[int], counts: list[int], grid: Any
) -> FloatArray:
    """RGB image: free white, unknown grey, occupied by the colour of the session with most
    returns in the cell."""
    idx = np.asarray(joined.keyframe_record_index, dtype=np.int64)
    origins = np.array([log.records[int(i)].laser_offset[:2] for i in idx]).reshape(-1, 2)
    g = occupancy_grid(joined, origins, grid)
    rows, cols = g.log_odds.shape
    hits = np.zeros((len(sessions), rows * cols))
    k0 = 0
    for j, count in enumerate(counts):
        for k in range(k0, k0 + count):
            p = joined.poses[k]
            c, s = math.cos(p[2]), math.sin(p[2])
            pts = np.asarray(joined.keyframe_points[k]).reshape(-1, 2)
            w = p[:2] + pts @ np.array([[c, s], [-s, c]])
            ij = np.floor((w - np.asarray(g.origin_m)) / g.resolution_m).astype(np.int64)
            ok = (ij[:, 0] >= 0) & (ij[:, 0] < cols) & (ij[:, 1] >= 0) & (ij[:, 1] < rows)
            np.add.at(hits[j], ij[ok, 1] * cols + ij[ok, 0], 1.0)
        k0 += count
    owner = hits.argmax(axis=0).reshape(rows, cols)
    prob = g.probability()
    img = np.full((rows, cols, 3), 0.5)
    img[g.log_odds < 0.0] = 1.0
    occ = prob >= OCCUPIED_P
    img[occ] = _COLOURS[np.asarray(sessions)[owner[occ]] % len(_COLOURS)]
    return img


def _write_rgb(path: Path, img: FloatArray) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import image

    image.imsave(str(path), img, origin="lower")


INTER_COLUMNS = (
    "from_session", "from_kf", "to_session", "to_kf", "from_t_s", "to_t_s", "source",
    "descriptor_distance", "dx_m", "dy_m", "dtheta_rad", "inliers", "fitness", "accepted",
    "believed", "reason", "opt_dx_m", "opt_dy_m", "opt_dtheta_rad",
)  # fmt: skip


def _write_inter_csv(path: Path, result: MultiSessionResult) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(INTER_COLUMNS)
        for c in result.closures:
            opt = ["", "", ""] if c.optimized is None else [f"{v:.6f}" for v in c.optimized]
            d = "" if math.isnan(c.descriptor_distance) else f"{c.descriptor_distance:.4f}"
            w.writerow(
                [
                    c.from_session, c.from_kf, c.to_session, c.to_kf,
                    f"{result.sessions[c.from_session].keyframe_times_s[c.from_kf]:.6f}",
                    f"{c.t_s:.6f}", c.source,
                    d, *(f"{v:.6f}" for v in c.transform), c.inliers, f"{c.fitness:.4f}",
                    int(c.accepted), int(c.believed), c.reason, *opt,
                ]
            )  # fmt: skip


def _finite(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def multi_session_summary(result: MultiSessionResult) -> dict[str, Any]:
    """Components, join events and inter-session closure counts, JSON-ready."""
    verified = [c for c in result.closures if c.source != "injected"]
    rejected = Counter(reason_kind(c.reason) for c in verified if not c.accepted)
    joined_kf = result.joined_keyframes()
    return {
        "sessions": len(result.sessions),
        "components": [members for _, members in sorted(result.components().items())],
        "joins": [
            {
                "t_s": e.t_s,
                "groups": [list(e.groups[0]), list(e.groups[1])],
                "via_sessions": list(e.via),
                "closures": e.closures,
                "keyframes": list(e.keyframes),
                "frame": [float(v) for v in e.frame],
            }
            for e in result.joins
        ],
        "keyframes_until_joined": joined_kf,
        "inter_closures": {
            "attempted": len(verified),
            "verified": sum(1 for c in verified if c.accepted),
            "believed": sum(1 for c in verified if c.believed),
            "rejected_by_reason": dict(sorted(rejected.items())),
            "injected": sum(1 for c in result.closures if c.source == "injected"),
            "injected_believed": sum(
                1 for c in result.closures if c.source == "injected" and c.believed
            ),
        },
        "runtime_s": _finite(result.runtime_s),
        "stats": {k: _finite(v) for k, v in sorted(result.stats.items())},
    }


def write_multi_session_outputs(
    out_dir: Path, result: MultiSessionResult, grid: GridOptions | None = None
) -> dict[str, Any]:
    """Writes every output into ``out_dir`` (created); returns the summary."""
    out_dir.mkdir(parents=True, exist_ok=True)
    doc = multi_session_summary(result)
    per_session = []
    for s, (r, log) in enumerate(zip(result.sessions, result.logs, strict=True)):
        _, sdoc = write_outputs(out_dir / f"session_{s}", r, log, grid)
        per_session.append({**sdoc, "component": result.component[s]})
    doc["per_session"] = per_session
    for comp, members in sorted(result.components().items()):
        if len(members) < 2:
            continue
        d = out_dir / f"component_{comp}"
        d.mkdir(exist_ok=True)
        joined, log = joined_result(result, comp)
        write_tum_poses(d / "trajectory.tum", joined.keyframe_times_s, joined.poses)
        write_tum_poses(d / "trajectory_scans.tum", *scan_poses(joined, log))
        write_graph_g2o(d / "graph.g2o", joined)
        counts = [result.sessions[s].num_keyframes for s in members]
        _write_rgb(d / "map.png", _session_map(joined, log, members, counts, grid))
        doc.setdefault("component_outputs", {})[str(comp)] = {
            "dir": d.name,
            "keyframes": joined.num_keyframes,
            "summary": {k: v for k, v in summary(joined, log).items() if k in ("edges",)},
        }
    _write_inter_csv(out_dir / "inter_closures.csv", result)
    (out_dir / "summary.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    return doc
