"""What the float32 sub-map costs a fusion: the fusion node fed the real closed sub-maps of
a desk-rig run as the in-memory link hands them over (float64) and as the network link
delivers them (float32 state, float32 upper-triangle covariance), round by round."""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from cslam_hil.link.codec import quantize
from cslam_hil.messages import ClosedSubmap
from cslam_hil.runtime.fusion_node import FusionNode

# Bounds for the measured effect (printed by the test): a sub-map's state is metres to tens
# of metres, float32 keeps 24 bits (6e-8 relative), the fusion adds its conditioning.
ORIGIN_TOLERANCE_M = 1e-4
YAW_TOLERANCE_RAD = 1e-5


def test_float32_submaps_fuse_to_the_float64_result_within_tolerance(
    real_submaps: list[tuple[int, ClosedSubmap]],
) -> None:
    rounds: dict[int, dict[str, ClosedSubmap]] = defaultdict(dict)
    for t, c in real_submaps:
        rounds[t][f"boat{c.vehicle_id}"] = c
    assert len(rounds) == 5
    assert all(len(r) == 2 for r in rounds.values())
    exact = FusionNode({"boat1": 1, "boat2": 2})
    f32 = FusionNode({"boat1": 1, "boat2": 2})
    worst_xy = worst_yaw = worst_sigma_rel = 0.0
    state_rel = 0.0
    for t in sorted(rounds):
        closed = rounds[t]
        a = exact.fuse(closed, t)
        b = f32.fuse({n: quantize(c) for n, c in closed.items()}, t)
        for c in closed.values():
            q = quantize(c)
            s, s32 = np.asarray(c.state), np.asarray(q.state)
            state_rel = max(
                state_rel, float(np.max(np.abs(s32 - s) / np.maximum(np.abs(s), 1e-30)))
            )
        for name in closed:
            oa, ob = np.asarray(a[name].origin), np.asarray(b[name].origin)
            worst_xy = max(worst_xy, float(np.hypot(*(oa[:2] - ob[:2]))))
            worst_yaw = max(worst_yaw, abs(float(oa[2] - ob[2])))
            Pa = np.asarray(a[name].covariance).reshape(3, 3)
            Pb = np.asarray(b[name].covariance).reshape(3, 3)
            rel = np.abs(np.sqrt(np.diag(Pb)) / np.sqrt(np.diag(Pa)) - 1.0)
            worst_sigma_rel = max(worst_sigma_rel, float(rel.max()))
    fa, fb = exact.global_features(), f32.global_features()
    assert len(fa) == len(fb)  # the same associations, the same map
    worst_feature = max(float(np.hypot(*(p - q))) for (p, _), (q, _) in zip(fa, fb, strict=True))
    print(
        f"\nfloat32 link vs float64 in-memory, {len(rounds)} rounds x 2 boats: origin "
        f"position {worst_xy:.3e} m, yaw {worst_yaw:.3e} rad, origin sigma (relative) "
        f"{worst_sigma_rel:.3e}, global features {worst_feature:.3e} m "
        f"({len(fa)} features); sub-map state rounding (relative) {state_rel:.3e}"
    )
    assert state_rel <= 2.0**-24
    assert 0.0 < worst_xy < ORIGIN_TOLERANCE_M  # quantization shows, and stays tiny
    assert worst_yaw < YAW_TOLERANCE_RAD
    assert worst_sigma_rel < 1e-4
    assert worst_feature < ORIGIN_TOLERANCE_M
