"""A survey world: seeded desert terrain, locust patches and their ground truth (GeoJSON).

The ground is flat at the home altitude (D = 0 in the local NED frame), the assumption
QGC's survey camera maths makes; dunes are shading, not relief.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from flightstack.geodetic import DEFAULT_HOME, Home, geodetic_to_ned, ned_to_geodetic
from sitl.world.errors import WorldError
from sitl.world.locusts import (
    PHASES,
    STAGES,
    Insects,
    LocustPatch,
    PatchSpec,
    patch_polygon,
    populate,
)
from sitl.world.terrain import Terrain, TerrainParams

#: How often each kind of patch is drawn: (stage, phase) -> weight.
DEFAULT_PATCH_MIX: dict[tuple[str, str], float] = {
    ("hopper", "gregarious"): 0.35,
    ("adult", "gregarious"): 0.30,
    ("adult", "solitary"): 0.25,
    ("hopper", "solitary"): 0.10,
}
#: Upper bound on the insects of one generated patch (keeps worlds in memory and fast).
MAX_PATCH_INSECTS = 60_000


@dataclass
class World:
    """Terrain, patches and insects of one seeded survey area (N, E metres around home)."""

    seed: int
    home: Home
    area_ne_m: np.ndarray
    patches: list[LocustPatch]
    insects: Insects
    terrain: Terrain

    def insects_in(
        self, n_min: float, e_min: float, n_max: float, e_max: float, margin_m: float = 0.1
    ) -> Insects:
        """The insects that may show in the box (centre within ``margin_m`` of it)."""
        return self.insects.in_box(n_min - margin_m, e_min - margin_m, n_max + margin_m,
                                   e_max + margin_m)  # fmt: skip

    def patch_at(self, n_m: float, e_m: float) -> LocustPatch | None:
        """The patch whose polygon contains the ground point, if any."""
        for patch in self.patches:
            if shapely.contains_xy(shapely.Polygon(patch.polygon_ne_m), n_m, e_m):
                return patch
        return None

    def ground_truth(self) -> dict[str, Any]:
        """The patches as a GeoJSON FeatureCollection (RFC 7946: lon/lat, CCW rings)."""
        features = []
        for p in self.patches:
            ring = np.asarray(shapely.Polygon(p.polygon_ne_m).exterior.coords)
            coords = [_lonlat(n, e, self.home) for n, e in ring]
            if _signed_area_lonlat(coords) < 0:
                coords = coords[::-1]
            clat, clon = _lonlat(float(p.centroid_ne_m[0]), float(p.centroid_ne_m[1]), self.home)[
                ::-1
            ]
            features.append(
                {
                    "type": "Feature",
                    "geometry": {"type": "Polygon", "coordinates": [coords]},
                    "properties": {
                        "patch_id": p.patch_id,
                        "stage": p.stage,
                        "phase": p.phase,
                        "density_per_m2": round(p.density_per_m2, 6),
                        "count": p.count,
                        "area_m2": round(p.area_m2, 3),
                        "centroid_lat_deg": round(clat, 8),
                        "centroid_lon_deg": round(clon, 8),
                        "density_class": p.density_class,
                        "formation": p.formation,
                        "size_class": p.size_class,
                        "maturity": p.maturity,
                        "instar": p.instar,
                        "mean_length_m": round(p.mean_length_m, 5),
                        "heading_deg": None
                        if math.isnan(p.heading_rad)
                        else round(math.degrees(p.heading_rad), 3),
                    },
                }
            )
        return {
            "type": "FeatureCollection",
            "world": {
                "seed": self.seed,
                "home": {
                    "lat_deg": self.home.lat_deg,
                    "lon_deg": self.home.lon_deg,
                    "alt_m": self.home.alt_m,
                },
                "sun_azimuth_deg": math.degrees(self.terrain.params.sun_azimuth_rad),
                "sun_elevation_deg": math.degrees(self.terrain.params.sun_elevation_rad),
                "insects": len(self.insects),
            },
            "features": features,
        }

    def write_ground_truth(self, path: str | Path) -> None:
        """Write ``ground_truth()`` to ``path`` (temporary name, then rename)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".part")
        tmp.write_text(json.dumps(self.ground_truth(), indent=1))
        tmp.replace(path)


def _lonlat(n: float, e: float, home: Home) -> list[float]:
    lat, lon, _ = ned_to_geodetic(np.array([float(n), float(e), 0.0]), home)
    # 8 decimals (about 1 mm) keeps the round trip well inside a centimetre.
    return [round(lon, 8), round(lat, 8)]


def _signed_area_lonlat(coords: list[list[float]]) -> float:
    x = np.array([c[0] for c in coords])
    y = np.array([c[1] for c in coords])
    return 0.5 * float(np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]))


def read_ground_truth(path: str | Path, home: Home | None = None) -> list[LocustPatch]:
    """The patches of a ground-truth GeoJSON, polygons back in N, E metres around home.

    ``home`` defaults to the one the file records.
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
        if home is None:
            h = doc["world"]["home"]
            home = Home(float(h["lat_deg"]), float(h["lon_deg"]), float(h["alt_m"]))
        patches = []
        for i, feat in enumerate(doc["features"]):
            props = feat["properties"]
            ring = feat["geometry"]["coordinates"][0]
            pts = np.array([geodetic_to_ned(lat, lon, home.alt_m, home)[:2] for lon, lat in ring])
            if len(pts) > 1 and np.allclose(pts[0], pts[-1]):
                pts = pts[:-1]
            centroid = geodetic_to_ned(
                props["centroid_lat_deg"], props["centroid_lon_deg"], home.alt_m, home
            )[:2]
            heading = props.get("heading_deg")
            patches.append(
                LocustPatch(
                    patch_id=int(props["patch_id"]),
                    polygon_ne_m=pts,
                    stage=str(props["stage"]),
                    phase=str(props["phase"]),
                    density_per_m2=float(props["density_per_m2"]),
                    count=int(props["count"]),
                    area_m2=float(props["area_m2"]),
                    centroid_ne_m=centroid,
                    density_class=str(props["density_class"]),
                    formation=str(props["formation"]),
                    size_class=str(props["size_class"]),
                    maturity=str(props["maturity"]),
                    instar=int(props["instar"]),
                    mean_length_m=float(props["mean_length_m"]),
                    heading_rad=math.nan if heading is None else math.radians(float(heading)),
                )
            )
            del i
    except (OSError, ValueError, KeyError, TypeError, IndexError) as exc:
        raise WorldError(f"{path}: not a ground-truth GeoJSON ({exc})") from exc
    return patches


def generate_world(
    seed: int,
    area_ne_m: np.ndarray,
    home: Home = DEFAULT_HOME,
    *,
    patch_count: int | None = None,
    patch_mix: dict[tuple[str, str], float] | None = None,
    patches: Sequence[PatchSpec] | None = None,
) -> World:
    """A world over the polygon ``area_ne_m`` (K, 2; N, E metres relative to home).

    With ``patches`` the given patches are placed as specified; otherwise ``patch_count``
    patches (default: one per 3 000 m², at least 3) are drawn from ``patch_mix``.
    """
    area = np.asarray(area_ne_m, dtype=float)
    if area.ndim != 2 or area.shape[1] != 2 or len(area) < 3 or not np.all(np.isfinite(area)):
        raise WorldError(
            f"area_ne_m must be a (K>=3, 2) array of finite N, E metres, got {area.shape}"
        )
    region = shapely.Polygon(area)
    if not region.is_valid or region.area <= 0.0:
        raise WorldError("area_ne_m is not a valid polygon (self-intersecting or empty)")
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x3041D])
    terrain = Terrain(TerrainParams.from_seed(int(seed)))
    specs = list(patches) if patches is not None else _random_specs(
        rng, region, patch_count, patch_mix or DEFAULT_PATCH_MIX
    )  # fmt: skip
    made: list[LocustPatch] = []
    insects: list[Insects] = []
    taken: list[shapely.Polygon] = []
    for spec in specs:
        poly = _place(rng, region, spec, taken)
        if poly is None:
            continue
        patch, bugs = populate(rng, len(made), spec, poly)
        taken.append(shapely.Polygon(poly))
        made.append(patch)
        insects.append(bugs)
    return World(
        seed=int(seed),
        home=home,
        area_ne_m=area,
        patches=made,
        insects=Insects.concat(insects).sorted_by_north(),
        terrain=terrain,
    )


def _random_specs(
    rng: np.random.Generator,
    region: shapely.Polygon,
    patch_count: int | None,
    mix: dict[tuple[str, str], float],
) -> list[PatchSpec]:
    for stage, phase in mix:
        if stage not in STAGES or phase not in PHASES:
            raise WorldError(f"patch_mix has an unknown kind {(stage, phase)!r}")
    count = patch_count if patch_count is not None else max(3, round(region.area / 3000.0))
    kinds = list(mix)
    weights = np.array([mix[k] for k in kinds], dtype=float)
    weights /= weights.sum()
    # Go round every kind first, so even a small world shows each phase and stage.
    order = [kinds[i] for i in np.argsort(-weights)][: min(count, len(kinds))]
    order += [kinds[i] for i in rng.choice(len(kinds), count - len(order), p=weights)]
    specs = []
    max_area = region.area / 6.0
    for stage, phase in order:
        if (stage, phase) == ("hopper", "gregarious"):
            density = math.exp(rng.uniform(math.log(15.0), math.log(250.0)))
            area = math.exp(rng.normal(math.log(60.0), 0.8))
        elif (stage, phase) == ("adult", "gregarious"):
            # Settled swarms: 50 /m² on average, 20–150 (FAO DLIS).
            density = float(np.clip(math.exp(rng.normal(math.log(50.0), 0.45)), 20.0, 150.0))
            area = math.exp(rng.normal(math.log(150.0), 0.7))
        elif (stage, phase) == ("adult", "solitary"):
            density = math.exp(rng.uniform(math.log(0.03), math.log(3.0)))
            area = math.exp(rng.normal(math.log(400.0), 0.6))
        else:
            density = math.exp(rng.uniform(math.log(0.2), math.log(5.0)))
            area = math.exp(rng.normal(math.log(100.0), 0.6))
        area = float(np.clip(area, 5.0, max_area))
        area = min(area, MAX_PATCH_INSECTS / density)
        specs.append(PatchSpec(stage=stage, phase=phase, density_per_m2=density, area_m2=area,
                               centre_ne_m=(0.0, 0.0)))  # fmt: skip
    return [_unplaced(s) for s in specs]


def _unplaced(spec: PatchSpec) -> PatchSpec:
    # centre NaN marks "place me anywhere in the area".
    return PatchSpec(spec.stage, spec.phase, spec.density_per_m2, (math.nan, math.nan),
                     spec.area_m2)  # fmt: skip


def _place(
    rng: np.random.Generator, region: shapely.Polygon, spec: PatchSpec, taken: list[shapely.Polygon]
) -> np.ndarray | None:
    if spec.polygon_ne_m is not None:
        return np.asarray(spec.polygon_ne_m, dtype=float)
    assert spec.centre_ne_m is not None and spec.area_m2 is not None
    elongation = (
        float(rng.uniform(1.0, 3.0)) if spec.stage == "hopper" else float(rng.uniform(1.0, 2.0))
    )
    heading = float(rng.uniform(0, 2 * math.pi)) if spec.heading_rad is None else spec.heading_rad
    if not math.isnan(spec.centre_ne_m[0]):
        return patch_polygon(rng, spec.centre_ne_m, spec.area_m2, elongation, heading)
    n_min, e_min, n_max, e_max = region.bounds
    for _ in range(60):
        centre = (float(rng.uniform(n_min, n_max)), float(rng.uniform(e_min, e_max)))
        poly = patch_polygon(rng, centre, spec.area_m2, elongation, heading)
        shape = shapely.Polygon(poly)
        if not region.contains(shape):
            continue
        if any(shape.distance(t) < 3.0 for t in taken):
            continue
        return poly
    return None
