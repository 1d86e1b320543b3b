"""The harbour world: a barge, a moored safety boat, buoys and optional pier piles.

Everything is in the local ENU frame (metres). The barge is a rectangle whose four corners
are point features; the safety boat, buoys and piles are circles whose centres are point
features (a laser sees their near surface, the feature is the centre). The world answers
the laser model's question, "where does this ray first hit something?", for static objects
and for circles that move (the other boats).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

__all__ = ["Barge", "Circle", "Feature", "HarbourWorld", "harbour_world"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Barge:
    """A rectangular barge: centre, length along its yaw axis, width across it."""

    center_enu_m: tuple[float, float]
    length_m: float
    width_m: float
    yaw_rad: float

    def corners_enu_m(self) -> FloatArray:
        """The four corners, counter-clockwise, shape (4, 2)."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        hl, hw = self.length_m / 2.0, self.width_m / 2.0
        local = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])
        rot = np.array([[c, -s], [s, c]])
        out: FloatArray = local @ rot.T + np.asarray(self.center_enu_m)
        return out

    def contains(self, xy_enu_m: FloatArray, margin_m: float = 0.0) -> bool:
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        d = np.asarray(xy_enu_m, dtype=float) - np.asarray(self.center_enu_m)
        along = c * d[0] + s * d[1]
        across = -s * d[0] + c * d[1]
        return bool(
            abs(along) <= self.length_m / 2 + margin_m
            and abs(across) <= self.width_m / 2 + margin_m
        )


@dataclass(frozen=True, slots=True)
class Circle:
    """A round object seen by the laser: buoy, pile, or the hull of a moored boat."""

    name: str
    kind: str  # "buoy", "safety_boat", "pile"
    center_enu_m: tuple[float, float]
    radius_m: float


@dataclass(frozen=True, slots=True)
class Feature:
    """A ground-truth point feature: what a perfect map would hold."""

    feature_id: int
    name: str
    kind: str  # "barge_corner", "safety_boat", "buoy", "pile"
    x_m: float
    y_m: float


@dataclass(frozen=True)
class HarbourWorld:
    """Static harbour geometry in ENU metres plus the geodetic origin of that frame."""

    barge: Barge
    circles: tuple[Circle, ...]
    origin_lat_deg: float
    origin_lon_deg: float
    water_depth_m: float
    _segments: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        corners = self.barge.corners_enu_m()
        seg = np.concatenate([corners, np.roll(corners, -1, axis=0)], axis=1)  # (4, 4): a, b
        object.__setattr__(self, "_segments", seg)

    def features(self) -> list[Feature]:
        out: list[Feature] = []
        for i, (x, y) in enumerate(self.barge.corners_enu_m()):
            out.append(Feature(i, f"barge_corner_{i}", "barge_corner", float(x), float(y)))
        for j, c in enumerate(self.circles):
            out.append(Feature(4 + j, c.name, c.kind, c.center_enu_m[0], c.center_enu_m[1]))
        return out

    def raycast(
        self,
        origin_enu_m: FloatArray,
        angles_world_rad: FloatArray,
        max_range_m: float,
        moving_circles: FloatArray | None = None,
    ) -> FloatArray:
        """Range of the first hit along each ray (inf when nothing within ``max_range_m``).

        ``moving_circles`` is an (M, 3) array of (x, y, radius) for dynamic objects.
        """
        ox, oy = float(origin_enu_m[0]), float(origin_enu_m[1])
        dx = np.cos(angles_world_rad)
        dy = np.sin(angles_world_rad)
        best = np.full(angles_world_rad.shape, np.inf)
        # Segments: solve o + t d = a + s (b - a), t > 0, 0 <= s <= 1.
        for ax, ay, bx, by in self._segments:
            ex, ey = bx - ax, by - ay
            denom = dx * ey - dy * ex
            with np.errstate(divide="ignore", invalid="ignore"):
                t = ((ax - ox) * ey - (ay - oy) * ex) / denom
                s = ((ax - ox) * dy - (ay - oy) * dx) / denom
            hit = (np.abs(denom) > 1e-12) & (t > 0.0) & (s >= 0.0) & (s <= 1.0)
            best = np.where(hit & (t < best), t, best)
        circles = [(c.center_enu_m[0], c.center_enu_m[1], c.radius_m) for c in self.circles]
        if moving_circles is not None:
            circles.extend((float(r[0]), float(r[1]), float(r[2])) for r in moving_circles)
        for cx, cy, r in circles:
            # |o + t d - c|^2 = r^2 -> t^2 + 2 t (d.(o-c)) + |o-c|^2 - r^2 = 0, nearest root.
            fx, fy = ox - cx, oy - cy
            if math.hypot(fx, fy) - r > max_range_m:
                continue
            b = dx * fx + dy * fy
            cterm = fx * fx + fy * fy - r * r
            disc = b * b - cterm
            with np.errstate(invalid="ignore"):
                t = -b - np.sqrt(disc)
            hit = (disc >= 0.0) & (t > 0.0)
            best = np.where(hit & (t < best), t, best)
        best[best > max_range_m] = np.inf
        return best


def harbour_world(
    rng: np.random.Generator | None = None,
    *,
    clutter: bool = False,
    origin_lat_deg: float = 39.5610,
    origin_lon_deg: float = 2.6290,
) -> HarbourWorld:
    """The standard scene: a 30 m x 10 m barge at the origin, the safety boat moored alongside,
    five buoys around it and, with ``clutter``, a row of pier piles.

    ``rng`` jitters buoy positions by up to 1 m so seeds give slightly different scenes; with
    None the scene is the nominal one.
    """
    barge = Barge(center_enu_m=(0.0, 0.0), length_m=30.0, width_m=10.0, yaw_rad=math.radians(20))
    c, s = math.cos(barge.yaw_rad), math.sin(barge.yaw_rad)

    def place(along_m: float, across_m: float) -> tuple[float, float]:
        # Positions are chosen in the barge's frame (along its length, across it), so the
        # scene keeps its shape whatever the barge's orientation.
        return (c * along_m - s * across_m, s * along_m + c * across_m)

    nominal_buoys = [(-20.0, 28.0), (15.0, 28.0), (-10.0, -28.0), (20.0, -28.0), (38.0, 0.0)]
    jitter = (
        rng.uniform(-1.0, 1.0, size=(len(nominal_buoys), 2))
        if rng is not None
        else np.zeros((len(nominal_buoys), 2))
    )
    # The safety boat is moored alongside, 3 m off the barge's north side: inside the inner
    # loop, so it occludes part of the barge from one side and is seen from the other.
    circles = [Circle("safety_boat", "safety_boat", place(5.0, 8.5), 1.2)]
    for i, ((a, b), (ja, jb)) in enumerate(zip(nominal_buoys, jitter, strict=True)):
        circles.append(Circle(f"buoy_{i}", "buoy", place(a + float(ja), b + float(jb)), 0.45))
    if clutter:
        # The pier the second boat leaves from: a row of piles west of the barge.
        for k in range(6):
            circles.append(Circle(f"pile_{k}", "pile", place(-80.0 + 6.0 * k, -30.0), 0.3))
    return HarbourWorld(
        barge=barge,
        circles=tuple(circles),
        origin_lat_deg=origin_lat_deg,
        origin_lon_deg=origin_lon_deg,
        water_depth_m=9.0,
    )
