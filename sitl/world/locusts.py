"""Desert locusts (*Schistocerca gregaria*) on the ground: patches of individual insects.

Biology (FAO *Desert Locust Guidelines* / pocket book; DLIS information sheets):

- adults 7–9 cm (females) and 6–7.5 cm (males), head to folded wing tips; hoppers about
  8 mm at the 1st instar, 20 mm at the 3rd and 50 mm at the 5th (4th interpolated, 33 mm);
- solitarious adults are sandy grey-brown and camouflaged; gregarious adults pink when
  immature and yellow when mature; gregarious hoppers black with yellow, solitarious
  hoppers green or sandy;
- a settled swarm averages about 50 adults per m² (20–150); hopper bands march in a
  common direction, the insects of settled swarms and solitarious populations face anywhere.

FAO's reporting classes (FAO locust glossary): adult density isolated < 25 /ha, scattered
25–500 /ha, group > 500 /ha; bands very small 1–25 m², small 25–2 500 m², medium
2 500 m²–10 ha, large 10–50 ha, very large > 50 ha; swarms very small < 1 km², small
1–10, medium 10–100, large 100–500, very large > 500 km².
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from sitl.world.errors import WorldError
from sitl.world.raster import Capsules

STAGES = ("hopper", "adult")
PHASES = ("solitary", "gregarious")

#: Hopper body length by instar (m), FAO figures for the 1st, 3rd and 5th instars.
HOPPER_LENGTH_M = {1: 0.008, 2: 0.012, 3: 0.020, 4: 0.033, 5: 0.050}
#: Height of the body above the ground (m): sets the length of an insect's shadow.
BODY_HEIGHT_M = {"hopper": 0.005, "adult": 0.012}


def fao_density_class(density_per_m2: float) -> str:
    """FAO adult density class: ``isolated`` < 25 /ha ≤ ``scattered`` ≤ 500 /ha < ``group``."""
    per_ha = density_per_m2 * 1e4
    if per_ha < 25.0:
        return "isolated"
    if per_ha <= 500.0:
        return "scattered"
    return "group"


def fao_band_size_class(area_m2: float) -> str:
    """FAO hopper band size class by infested area."""
    for limit, name in ((25.0, "very small"), (2500.0, "small"), (1e5, "medium"), (5e5, "large")):
        if area_m2 <= limit:
            return name
    return "very large"


def fao_swarm_size_class(area_m2: float) -> str:
    """FAO swarm size class by area."""
    km2 = area_m2 / 1e6
    for limit, name in ((1.0, "very small"), (10.0, "small"), (100.0, "medium"), (500.0, "large")):
        if km2 < limit:
            return name
    return "very large"


@dataclass(frozen=True)
class LocustPatch:
    """One infested area and its ground truth.

    ``density_class`` is FAO's density class of the realised density; gregarious patches
    are also a ``formation`` (``band`` of hoppers, settled ``swarm`` of adults) with FAO's
    ``size_class``; solitarious patches have formation ``none`` and size class ``""``.
    """

    patch_id: int
    polygon_ne_m: np.ndarray
    stage: str
    phase: str
    density_per_m2: float
    count: int
    area_m2: float
    centroid_ne_m: np.ndarray
    density_class: str
    formation: str
    size_class: str
    maturity: str  # "immature" | "mature" for adults, "" for hoppers
    instar: int  # 1–5 for hoppers, 0 for adults
    mean_length_m: float
    heading_rad: float  # march direction of a band; NaN where headings are random


@dataclass(frozen=True)
class PatchSpec:
    """A patch to place: give ``polygon_ne_m``, or ``centre_ne_m`` and ``area_m2``."""

    stage: str
    phase: str
    density_per_m2: float
    centre_ne_m: tuple[float, float] | None = None
    area_m2: float | None = None
    polygon_ne_m: np.ndarray | None = None
    maturity: str | None = None
    instar: int | None = None
    heading_rad: float | None = None

    def __post_init__(self) -> None:
        if self.stage not in STAGES:
            raise WorldError(f"patch stage must be one of {STAGES}, got {self.stage!r}")
        if self.phase not in PHASES:
            raise WorldError(f"patch phase must be one of {PHASES}, got {self.phase!r}")
        if not (math.isfinite(self.density_per_m2) and self.density_per_m2 > 0.0):
            raise WorldError(f"patch density_per_m2 must be > 0, got {self.density_per_m2}")
        if self.polygon_ne_m is None and (self.centre_ne_m is None or self.area_m2 is None):
            raise WorldError("a patch needs polygon_ne_m, or centre_ne_m and area_m2")
        if self.instar is not None and self.instar not in HOPPER_LENGTH_M:
            raise WorldError(f"hopper instar must be 1–5, got {self.instar}")


@dataclass
class Insects:
    """Individual insects, sorted by north coordinate (for fast box queries)."""

    n_m: np.ndarray
    e_m: np.ndarray
    heading_rad: np.ndarray
    length_m: np.ndarray
    width_m: np.ndarray
    height_m: np.ndarray
    color_a: np.ndarray
    color_b: np.ndarray
    stripes: np.ndarray
    patch_id: np.ndarray

    def __len__(self) -> int:
        return len(self.n_m)

    def take(self, index: np.ndarray) -> Insects:
        return Insects(
            self.n_m[index],
            self.e_m[index],
            self.heading_rad[index],
            self.length_m[index],
            self.width_m[index],
            self.height_m[index],
            self.color_a[index],
            self.color_b[index],
            self.stripes[index],
            self.patch_id[index],
        )

    @staticmethod
    def concat(parts: list[Insects]) -> Insects:
        names = (
            "n_m", "e_m", "heading_rad", "length_m", "width_m", "height_m",
            "color_a", "color_b", "stripes", "patch_id",
        )  # fmt: skip
        if not parts:
            z = np.zeros(0)
            return Insects(z, z, z, z, z, z, np.zeros((0, 3)), np.zeros((0, 3)), z,
                           np.zeros(0, dtype=np.int64))  # fmt: skip
        return Insects(*(np.concatenate([getattr(p, n) for p in parts]) for n in names))

    def sorted_by_north(self) -> Insects:
        return self.take(np.argsort(self.n_m, kind="stable"))

    def in_box(self, n_min: float, e_min: float, n_max: float, e_max: float) -> Insects:
        """The insects whose centre lies in the box (the list must be sorted by north)."""
        lo, hi = np.searchsorted(self.n_m, [n_min, n_max])
        idx = np.arange(lo, hi)
        e = self.e_m[lo:hi]
        return self.take(idx[(e >= e_min) & (e <= e_max)])

    def head_tail_ne(self) -> tuple[np.ndarray, np.ndarray]:
        """Ends of each body's axis (n, 2): head then tail, the full body length apart."""
        half = 0.5 * self.length_m
        d = np.column_stack([np.cos(self.heading_rad), np.sin(self.heading_rad)]) * half[:, None]
        c = np.column_stack([self.n_m, self.e_m])
        return c + d, c - d

    def capsules(self) -> Capsules:
        """Bodies as capsules whose whole extent (caps included) is the body length."""
        r = 0.5 * self.width_m
        half = np.maximum(0.5 * self.length_m - r, 0.0)
        dn = np.cos(self.heading_rad) * half
        de = np.sin(self.heading_rad) * half
        return Capsules(
            self.n_m - dn, self.e_m - de, self.n_m + dn, self.e_m + de, r,
            self.color_a, self.color_b, self.stripes, np.full(len(self), 0.95),
            np.full(len(self), 0.25),
        )  # fmt: skip


def patch_polygon(
    rng: np.random.Generator, centre_ne_m: tuple[float, float], area_m2: float, elongation: float,
    heading_rad: float,
) -> np.ndarray:  # fmt: skip
    """An irregular blob of ``area_m2`` (K, 2), stretched ``elongation`` along the heading."""
    k = 28
    theta = np.linspace(0.0, 2 * math.pi, k, endpoint=False)
    radius = np.ones(k)
    for harmonic in range(2, 6):
        radius += rng.uniform(0.0, 0.25 / harmonic * 2) * np.cos(
            harmonic * theta + rng.uniform(0, 2 * math.pi)
        )
    radius = np.clip(radius, 0.35, None)
    x = radius * np.cos(theta) * math.sqrt(elongation)
    y = radius * np.sin(theta) / math.sqrt(elongation)
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    pts = np.column_stack([c * x - s * y, s * x + c * y])
    scale = math.sqrt(area_m2 / shapely.Polygon(pts).area)
    return pts * scale + np.asarray(centre_ne_m, dtype=float)


def map_ccw(polygon_ne_m: np.ndarray) -> np.ndarray:
    """The ring ordered counter-clockwise on a map (east right, north up), as RFC 7946 wants."""
    pts = np.asarray(polygon_ne_m, dtype=float)
    n, e = pts[:, 0], pts[:, 1]
    signed = 0.5 * float(np.sum(e * np.roll(n, -1) - np.roll(e, -1) * n))
    return pts if signed >= 0.0 else pts[::-1].copy()


_ADULT_COLOURS = {
    ("solitary", "immature"): ((150.0, 128.0, 96.0), (112.0, 94.0, 70.0)),
    ("solitary", "mature"): ((158.0, 136.0, 100.0), (118.0, 100.0, 74.0)),
    ("gregarious", "immature"): ((184.0, 92.0, 88.0), (140.0, 70.0, 66.0)),
    ("gregarious", "mature"): ((226.0, 196.0, 62.0), (186.0, 150.0, 40.0)),
}


def populate(
    rng: np.random.Generator, patch_id: int, spec: PatchSpec, polygon_ne_m: np.ndarray
) -> tuple[LocustPatch, Insects]:
    """Scatter the insects of one patch (Poisson count) and describe it."""
    polygon_ne_m = map_ccw(polygon_ne_m)
    poly = shapely.Polygon(polygon_ne_m)
    if not poly.is_valid or poly.area <= 0.0:
        raise WorldError(f"patch {patch_id}: polygon is not a valid area")
    area = float(poly.area)
    expected = spec.density_per_m2 * area
    if expected > 2_000_000:
        raise WorldError(f"patch {patch_id}: {expected:.0f} insects is more than the world holds")
    count = int(rng.poisson(expected))
    n_min, e_min, n_max, e_max = poly.bounds
    pts = np.zeros((0, 2))
    while len(pts) < count:
        need = count - len(pts)
        cand = np.column_stack(
            [rng.uniform(n_min, n_max, 2 * need + 16), rng.uniform(e_min, e_max, 2 * need + 16)]
        )
        inside = shapely.contains_xy(poly, cand[:, 0], cand[:, 1])
        pts = np.vstack([pts, cand[inside]])
    pts = pts[:count]

    gregarious = spec.phase == "gregarious"
    if spec.stage == "adult":
        maturity = spec.maturity or str(rng.choice(["immature", "mature"], p=[0.3, 0.7]))
        female = rng.uniform(size=count) < 0.5
        length = np.where(
            female, rng.uniform(0.070, 0.090, count), rng.uniform(0.060, 0.075, count)
        )
        width = length * rng.uniform(0.15, 0.19, count)
        col_a, col_b = _ADULT_COLOURS[(spec.phase, maturity)]
        stripes = np.full(count, 0.0 if gregarious else 3.0)
        instar = 0
    else:
        maturity = ""
        instar = spec.instar or int(rng.integers(3, 6))
        length = HOPPER_LENGTH_M[instar] * rng.uniform(0.88, 1.12, count)
        width = length * rng.uniform(0.2, 0.25, count)
        if gregarious:
            col_a, col_b = (34.0, 28.0, 22.0), (228.0, 188.0, 52.0)
            stripes = np.full(count, 5.0)
        else:
            green = rng.uniform() < 0.6
            col_a = (118.0, 148.0, 72.0) if green else (170.0, 150.0, 104.0)
            col_b = (96.0, 122.0, 60.0) if green else (136.0, 118.0, 82.0)
            stripes = np.full(count, 0.0)
    if gregarious and spec.stage == "hopper":
        heading = (
            float(rng.uniform(0, 2 * math.pi)) if spec.heading_rad is None else spec.heading_rad
        )
        headings = rng.vonmises(heading, 4.0, count)
    else:
        heading = math.nan
        headings = rng.uniform(0, 2 * math.pi, count)
    tint = rng.uniform(0.85, 1.15, (count, 1))
    insects = Insects(
        pts[:, 0].copy(),
        pts[:, 1].copy(),
        headings,
        length,
        width,
        np.full(count, BODY_HEIGHT_M[spec.stage]),
        np.clip(np.asarray(col_a) * tint, 0, 255),
        np.clip(np.asarray(col_b) * tint, 0, 255),
        stripes,
        np.full(count, patch_id, dtype=np.int64),
    )
    density = count / area
    if gregarious:
        formation = "band" if spec.stage == "hopper" else "swarm"
        size_class = (
            fao_band_size_class(area) if formation == "band" else fao_swarm_size_class(area)
        )
    else:
        formation, size_class = "none", ""
    centroid = np.array([poly.centroid.x, poly.centroid.y])
    patch = LocustPatch(
        patch_id=patch_id,
        polygon_ne_m=np.asarray(polygon_ne_m, dtype=float),
        stage=spec.stage,
        phase=spec.phase,
        density_per_m2=density,
        count=count,
        area_m2=area,
        centroid_ne_m=centroid,
        density_class=fao_density_class(density),
        formation=formation,
        size_class=size_class,
        maturity=maturity,
        instar=instar,
        mean_length_m=float(np.mean(length))
        if count
        else (0.075 if spec.stage == "adult" else HOPPER_LENGTH_M[instar]),
        heading_rad=heading,
    )
    return patch, insects
