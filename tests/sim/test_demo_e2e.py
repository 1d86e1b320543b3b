"""End to end: simulated harbour -> encoders -> emulators (ptys, TCP) -> boat daemons built
from configuration files (real drivers, EKF-SLAM sub-maps) + the fusion node (CLSF) -> one
MCAP per boat -> single-boat replays -> analysis, against golden values.

The scenario is short (60 s, GNSS withheld after 30 s) and seeded; the rig runs in lock
step, so the run is deterministic and the numbers are compared with
``tests/golden/demo_e2e.json`` within the tolerances stored there (they absorb floating
point differences between compilers and BLAS builds, not behaviour changes). After a
deliberate change, regenerate with ``CSLAM_UPDATE_GOLDEN=1 pytest tests/sim/test_demo_e2e.py``
and review the diff.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import pytest

from cslam_hil.analysis import analyze
from cslam_hil.config import load_config
from cslam_hil.recording import read_messages
from cslam_hil.runtime.replay import replay
from cslam_hil.sim.demo import DemoOptions, DemoResult, run_demo

GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "demo_e2e.json"
OPTIONS = DemoOptions(vehicles=2, duration_s=60.0, seed=3, gps_withheld_after_s=30.0)
TOLERANCE = {"ate_rmse_m": {"abs": 0.003, "rel": 0.05}, "mean_cov_norm_m2": {"rel": 0.05}}


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> DemoResult:
    return run_demo(tmp_path_factory.mktemp("demo"), OPTIONS)


def _summary(r: DemoResult) -> dict[str, Any]:
    m = r.metrics
    out: dict[str, Any] = {"fusions": r.fusions, "vehicles": {}}
    for v, d in m["vehicles"].items():
        out["vehicles"][v] = {
            label: {
                "ate_rmse_m": round(d[label]["ate_rmse_m"], 4),
                "mean_cov_norm_m2": round(d[label]["mean_cov_norm_m2"], 5),
                "ate_vs_sim_truth_m": round(
                    m["vehicles_vs_simulation_truth"][v][label]["ate_rmse_m"], 4
                ),
            }
            for label in ("clsf", "single")
        }
    return out


def test_end_to_end_matches_golden(demo: DemoResult) -> None:
    got = _summary(demo)
    if os.environ.get("CSLAM_UPDATE_GOLDEN") == "1":
        GOLDEN.write_text(
            json.dumps(
                {
                    "options": {
                        "vehicles": OPTIONS.vehicles,
                        "duration_s": OPTIONS.duration_s,
                        "seed": OPTIONS.seed,
                    },
                    "tolerance": TOLERANCE,
                    **got,
                },
                indent=2,
                sort_keys=True,
            )
            + "\n"
        )
    want = json.loads(GOLDEN.read_text())
    assert got["fusions"] == want["fusions"]
    for v, labels in want["vehicles"].items():
        for label, w in labels.items():
            g = got["vehicles"][v][label]
            for key in ("ate_rmse_m", "ate_vs_sim_truth_m"):
                assert g[key] == pytest.approx(w[key], **TOLERANCE["ate_rmse_m"]), (v, label, key)
            assert g["mean_cov_norm_m2"] == pytest.approx(
                w["mean_cov_norm_m2"], **TOLERANCE["mean_cov_norm_m2"]
            ), (v, label)


def test_clsf_beats_single_boat_for_every_boat(demo: DemoResult) -> None:
    # Item 6's relation on the short scenario (the demo's defaults are checked by hand and in
    # the closing note): lower ATE against the withheld GNSS and lower covariance norm.
    for v, d in demo.metrics["vehicles"].items():
        assert d["clsf"]["ate_rmse_m"] < d["single"]["ate_rmse_m"], v
        assert d["clsf"]["mean_cov_norm_m2"] < d["single"]["mean_cov_norm_m2"], v
        assert d["ate_ratio_clsf_over_single"] < 1.0
        assert d["cov_norm_ratio_clsf_over_single"] < 1.0


def test_every_sensor_went_through_its_driver(demo: DemoResult) -> None:
    sensors = demo.metrics["rig"]["sensors"]
    for v, counts in demo.counts.items():
        assert set(sensors[v]) == {"gps", "compass", "dvl", "fog", "laser"}
        assert sensors[v]["laser"]["transport"] == "tcp"
        assert sensors[v]["fog"]["transport"] == "pty"
        est = counts["estimator"]
        # 100 Hz FOG, 5 Hz DVL and laser over 60 s, all decoded by the drivers.
        assert est["yaw_rate"]["input"] > 5900
        assert sum(est["velocity"].values()) == pytest.approx(300, abs=3)
        assert sum(est["laser"].values()) > 300  # outcomes per feature and per scan
        assert est["laser"]["accepted"] > 100
        assert counts["submaps_closed"] == demo.fusions


def test_boats_are_daemons_from_config_files(demo: DemoResult) -> None:
    for path, name in zip(demo.configs, ("boat1", "boat2"), strict=True):
        cfg = load_config(path)  # an ordinary configuration (config check passes)
        assert cfg.display_name == name
        assert {s.transport for s in cfg.sensors.values()} == {"serial", "tcp"}
        assert cfg.sensors["fog"].port.startswith("/dev/pts/")
        assert cfg.sensors["laser"].host == "127.0.0.1"


def test_boat_log_replays_bit_identically_with_the_link(demo: DemoResult, tmp_path: Path) -> None:
    # The fusion node's sub-map closings and origin updates are link events in the log: a
    # replay with them reproduces the live CLSF estimates exactly, without them the
    # single-boat baseline (which the demo wrote).
    again = tmp_path / "boat1_again.mcap"
    replay(demo.mcaps[0], again)
    live = [m.data for m in read_messages(demo.mcaps[0])[0] if m.topic == "/estimate"]
    rerun = [m.data for m in read_messages(again)[0] if m.topic == "/estimate"]
    assert len(live) > 100
    assert rerun == live
    single = [m.data for m in read_messages(demo.single_mcaps[0])[0] if m.topic == "/estimate"]
    assert single != live


def test_clsf_fuses_and_lowers_covariance(demo: DemoResult) -> None:
    # The first when GNSS is withheld (30 s), then every 5 s to the end at 60 s.
    assert demo.fusions == 7
    events = demo.metrics["fusion_events"]
    # Sub-maps re-observe mapped features, so fusions impose constraints; not all of them:
    # at the first the boats are at the barge and the pier (nothing in common), and a boat
    # in open water between them brings no features.
    assert sum(ev["duplicates_found"] > 0 for ev in events) >= len(events) // 2
    for ev in events:
        for before, after in zip(
            ev["position_trace_before_m2"], ev["position_trace_after_m2"], strict=True
        ):
            assert after <= before + 1e-12


def test_report_figures_exist_and_are_not_empty(demo: DemoResult) -> None:
    out = demo.report_path.parent
    for name in demo.metrics["figures"]:
        assert (out / name).stat().st_size > 10_000, name
    assert demo.report_path.stat().st_size > 1000
    for v in ("boat1", "boat2"):
        assert (out / "tum" / f"{v}_clsf.tum").stat().st_size > 0
        assert (out / "g2o" / f"{v}_single.g2o").stat().st_size > 0


def test_truncated_mcap_is_analysed_on_what_is_there(demo: DemoResult, tmp_path: Path) -> None:
    cut = tmp_path / "boat1_cut.mcap"
    shutil.copy(demo.mcaps[0], cut)
    data = cut.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    r = analyze([cut], tmp_path / "out", gps_as_truth=True, exports=False)
    assert r.metrics["truncated"]
    full = demo.metrics["vehicles"]["boat1"]["clsf"]["samples"]
    part = r.metrics["vehicles"]["boat1"]["clsf"]["samples"]
    assert 0 < part < full
