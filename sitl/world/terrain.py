"""The procedural desert ground: a seeded, pure function of ground coordinates.

Layers, from large to small (scales from field descriptions of the Afar/Somali lowland
recession area and aeolian geomorphology, e.g. Bagnold, *The Physics of Blown Sand*, 1941:
dunes tens of metres apart, wind ripples 5–20 cm apart):

- sand colour varying over tens of metres, dunes shaded by one sun (Lambert),
- gravel lag patches (reg) with pebbles, wind ripples on the sand between them,
- per-pixel grain,
- discrete objects: pebbles, camel/goat dung pellets, twigs, rocks and dry shrubs, each
  casting a shadow away from the same sun.

Smooth layers live on a fixed 25 cm world lattice and objects on 8 m world cells seeded
by the cell index, so two frames that see the same ground see the same desert.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from sitl.world.noise import fbm, fbm_points, hash01
from sitl.world.raster import Capsules

#: Spacing of the lattice on which the smooth layers are evaluated (m).
COARSE_SPACING_M = 0.25
#: Side of the square cells that own the discrete objects (m).
CELL_M = 8.0
#: The largest distance an object or its shadow reaches from its cell (m).
OBJECT_REACH_M = 3.5

_SAND_A = (214.0, 184.0, 138.0)
_SAND_B = (198.0, 160.0, 112.0)
_GRAVEL = (150.0, 128.0, 104.0)


@dataclass(frozen=True)
class TerrainParams:
    """The figures that make one desert; ``from_seed`` draws a plausible set."""

    seed: int
    sun_azimuth_rad: float
    sun_elevation_rad: float
    dune_azimuth_rad: float
    dune_wavelength_m: float
    dune_amplitude_m: float
    ripple_azimuth_rad: float
    ripple_wavelength_m: float
    gravel_threshold: float
    rock_density_per_m2: float
    shrub_density_per_m2: float
    litter_density_per_m2: float

    @classmethod
    def from_seed(cls, seed: int) -> TerrainParams:
        rng = np.random.default_rng([int(seed), 0x7E77A1])
        return cls(
            seed=int(seed),
            sun_azimuth_rad=float(rng.uniform(0.0, 2.0 * math.pi)),
            # Surveys fly mid-morning to mid-afternoon: sun 30–70° above the horizon.
            sun_elevation_rad=float(np.radians(rng.uniform(30.0, 70.0))),
            dune_azimuth_rad=float(rng.uniform(0.0, math.pi)),
            dune_wavelength_m=float(rng.uniform(25.0, 70.0)),
            dune_amplitude_m=float(rng.uniform(0.3, 2.0)),
            ripple_azimuth_rad=float(rng.uniform(0.0, math.pi)),
            ripple_wavelength_m=float(rng.uniform(0.07, 0.15)),
            gravel_threshold=float(rng.uniform(0.45, 0.62)),
            rock_density_per_m2=float(rng.uniform(0.01, 0.08)),
            shrub_density_per_m2=float(rng.uniform(0.005, 0.04)),
            litter_density_per_m2=float(rng.uniform(0.3, 2.0)),
        )

    @property
    def sun_ne(self) -> np.ndarray:
        """Horizontal unit vector toward the sun (N, E)."""
        return np.array([math.cos(self.sun_azimuth_rad), math.sin(self.sun_azimuth_rad)])

    def shadow_offset_ne_m(self, height_m: np.ndarray | float) -> np.ndarray:
        """Where the shadow of a point ``height_m`` above the ground falls, relative to it."""
        length = np.asarray(height_m, dtype=float) / math.tan(self.sun_elevation_rad)
        return -np.multiply.outer(length, self.sun_ne)

    def packed(self) -> np.ndarray:
        """The figures the kernels read, as one float array."""
        sun = (
            math.cos(self.sun_elevation_rad) * math.cos(self.sun_azimuth_rad),
            math.cos(self.sun_elevation_rad) * math.sin(self.sun_azimuth_rad),
            math.sin(self.sun_elevation_rad),
        )
        return np.array(
            [
                *sun,
                math.cos(self.dune_azimuth_rad) / self.dune_wavelength_m,
                math.sin(self.dune_azimuth_rad) / self.dune_wavelength_m,
                self.dune_amplitude_m,
                self.gravel_threshold,
                2 * math.pi * math.cos(self.ripple_azimuth_rad) / self.ripple_wavelength_m,
                2 * math.pi * math.sin(self.ripple_azimuth_rad) / self.ripple_wavelength_m,
                # Ripples catch the light when the sun shines across their crests.
                math.cos(self.ripple_azimuth_rad - self.sun_azimuth_rad),
            ]
        )


@njit(cache=True)
def _smoothstep(a: float, b: float, x: float) -> float:
    t = min(max((x - a) / (b - a), 0.0), 1.0)
    return t * t * (3.0 - 2.0 * t)


@njit(cache=True)
def _dune_height(n: float, e: float, p: np.ndarray, seed: int) -> float:
    phase = 2.0 * math.pi * (n * p[3] + e * p[4]) + 4.0 * fbm(n / 60.0, e / 60.0, seed + 3, 2)
    # Asymmetric profile: a gentle windward slope and a steeper lee face.
    return p[5] * (math.sin(phase) + 0.3 * math.sin(2.0 * phase))


@njit(cache=True)
def gravel_cover(n: float, e: float, threshold: float, seed: int) -> float:
    """Share of gravel lag (0 = open sand, 1 = gravel) at a ground point."""
    return _smoothstep(threshold, threshold + 0.08, fbm(n / 18.0, e / 18.0, seed + 4, 3))


@njit(cache=True, nogil=True)
def coarse_fields(ci0: int, cj0: int, rows: int, cols: int, p: np.ndarray, seed: int) -> np.ndarray:
    """Smooth layers on the world lattice: RGB, ripple amplitude, ripple phase warp."""
    out = np.empty((rows, cols, 5), dtype=np.float32)
    s = COARSE_SPACING_M
    for i in range(rows):
        n = (ci0 + i) * s
        for j in range(cols):
            e = (cj0 + j) * s
            v1 = fbm(n / 30.0, e / 30.0, seed + 1, 4)
            v2 = fbm(n / 3.0, e / 3.0, seed + 2, 3)
            g = gravel_cover(n, e, p[6], seed)
            d = 0.25
            dhdn = (_dune_height(n + d, e, p, seed) - _dune_height(n - d, e, p, seed)) / (2 * d)
            dhde = (_dune_height(n, e + d, p, seed) - _dune_height(n, e - d, p, seed)) / (2 * d)
            norm = math.sqrt(dhdn * dhdn + dhde * dhde + 1.0)
            # Lambert shading relative to flat ground, the normal being (-dh/dn, -dh/de, 1).
            lam = (-dhdn * p[0] - dhde * p[1] + p[2]) / (norm * p[2])
            lam = min(max(lam, 0.55), 1.3)
            bright = lam * (0.92 + 0.16 * v2)
            mottle = 0.85 + 0.3 * hash01(ci0 + i, cj0 + j, seed + 9)
            for c in range(3):
                sand = _SAND_A[c] + (_SAND_B[c] - _SAND_A[c]) * v1
                grav = _GRAVEL[c] * (0.8 + 0.3 * v2) * mottle
                out[i, j, c] = (sand * (1.0 - g) + grav * g) * bright
            out[i, j, 3] = (1.0 - g) * (0.3 + 0.7 * fbm(n / 6.0, e / 6.0, seed + 5, 2))
            out[i, j, 4] = 8.0 * fbm(n / 2.5, e / 2.5, seed + 6, 2)
    return out


_RIPPLE_LUT_SIZE = 1024


def _ripple_lut() -> np.ndarray:
    phase = np.arange(_RIPPLE_LUT_SIZE) * (2 * math.pi / _RIPPLE_LUT_SIZE)
    return (np.sin(phase) + 0.35 * np.sin(2 * phase)).astype(np.float64)


#: One period of the asymmetric wind-ripple profile (sharper crest, flatter trough).
RIPPLE_PROFILE = _ripple_lut()
#: Spacing of the grain lattice (m): grain is a pure function of ground position.
GRAIN_M = 0.008


@njit(cache=True, fastmath=True, nogil=True)
def shade_ground(
    img: np.ndarray, h_img_to_ground: np.ndarray, u0: float, v0: float, coarse: np.ndarray,
    ci0: int, cj0: int, p: np.ndarray, seed: int, lut: np.ndarray,
) -> None:  # fmt: skip
    """Fill ``img`` (H, W, 3) with the ground each pixel sees.

    ``h_img_to_ground`` maps full-image pixels ``(u, v, 1)`` to ground ``(N, E, 1)``;
    ``img`` holds the window whose top-left pixel is ``(u0, v0)``.
    """
    rows = img.shape[0]
    cols = img.shape[1]
    inv = 1.0 / COARSE_SPACING_M
    ch = coarse.shape[0] - 2
    cw = coarse.shape[1] - 2
    lut_scale = lut.shape[0] / (2.0 * math.pi)
    lut_mask = lut.shape[0] - 1
    ripple_gain = 0.05 + 0.07 * abs(p[9])
    inv_grain = 1.0 / GRAIN_M
    m = h_img_to_ground
    for r in range(rows):
        v = v0 + r
        bx = m[0, 1] * v + m[0, 2]
        by = m[1, 1] * v + m[1, 2]
        bz = m[2, 1] * v + m[2, 2]
        for c in range(cols):
            u = u0 + c
            wz = 1.0 / (m[2, 0] * u + bz)
            n = (m[0, 0] * u + bx) * wz
            e = (m[1, 0] * u + by) * wz
            a = n * inv - ci0
            b = e * inv - cj0
            ia = min(max(int(math.floor(a)), 0), ch)
            ib = min(max(int(math.floor(b)), 0), cw)
            ta = min(max(a - ia, 0.0), 1.0)
            tb = min(max(b - ib, 0.0), 1.0)
            w00 = (1 - ta) * (1 - tb)
            w01 = (1 - ta) * tb
            w10 = ta * (1 - tb)
            w11 = ta * tb
            amp = (
                w00 * coarse[ia, ib, 3] + w01 * coarse[ia, ib + 1, 3]
                + w10 * coarse[ia + 1, ib, 3] + w11 * coarse[ia + 1, ib + 1, 3]
            )  # fmt: skip
            warp = (
                w00 * coarse[ia, ib, 4] + w01 * coarse[ia, ib + 1, 4]
                + w10 * coarse[ia + 1, ib, 4] + w11 * coarse[ia + 1, ib + 1, 4]
            )  # fmt: skip
            phase = n * p[7] + e * p[8] + warp
            k = int(phase * lut_scale) & lut_mask
            f = 1.0 + amp * ripple_gain * lut[k]
            g = hash01(int(math.floor(n * inv_grain)), int(math.floor(e * inv_grain)), seed + 11)
            f *= 0.965 + 0.07 * g
            for ch_i in range(3):
                val = (
                    w00 * coarse[ia, ib, ch_i] + w01 * coarse[ia, ib + 1, ch_i]
                    + w10 * coarse[ia + 1, ib, ch_i] + w11 * coarse[ia + 1, ib + 1, ch_i]
                )  # fmt: skip
                img[r, c, ch_i] = np.uint8(min(max(val * f + 0.5, 0.0), 255.0))


@dataclass(frozen=True)
class GroundObjects:
    """The discrete ground objects near a box: shadows to cast first, then bodies to paint."""

    shadows: Capsules
    shadow_strength: np.ndarray
    bodies: Capsules
    kinds: np.ndarray  # one code per body: see OBJECT_KINDS


#: Codes of the ground objects (``GroundObjects.kinds``); the tile generator uses them to
#: aim hard negatives.
OBJECT_KINDS = ("pebble", "pellet", "twig", "rock", "shrub")
#: Object layers: (cell side m, reach m). Small litter lives in small cells so that a small
#: window generates little; rocks and shrubs (with long shadows) in large ones.
LAYERS = ((2.0, 0.25), (CELL_M, OBJECT_REACH_M))


def _bodies_to_capsules(rows: np.ndarray) -> Capsules:
    return Capsules(rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3], rows[:, 4], rows[:, 5:8],
                    rows[:, 8:11], rows[:, 11], rows[:, 12], rows[:, 13])  # fmt: skip


def _box_mask(
    rows: np.ndarray, n_min: float, e_min: float, n_max: float, e_max: float
) -> np.ndarray:
    r = rows[:, 4]
    return (
        (np.maximum(rows[:, 0], rows[:, 2]) + r >= n_min)
        & (np.minimum(rows[:, 0], rows[:, 2]) - r <= n_max)
        & (np.maximum(rows[:, 1], rows[:, 3]) + r >= e_min)
        & (np.minimum(rows[:, 1], rows[:, 3]) - r <= e_max)
    )


class Terrain:
    """The desert of one world: the smooth layers and the objects of any box of ground.

    Object cells are cached (bounded), so rendering many frames or tiles of one world is
    cheap; a cache is an optimisation only, the cells are pure functions of their index.
    """

    def __init__(self, params: TerrainParams, cache_cells: int = 4096) -> None:
        self.params = params
        self._packed = params.packed()
        self._cache: dict[tuple[int, int, int], tuple[np.ndarray, np.ndarray]] = {}
        self._cache_cells = cache_cells

    @property
    def packed(self) -> np.ndarray:
        return self._packed

    def coarse_for(
        self, n_min: float, e_min: float, n_max: float, e_max: float
    ) -> tuple[np.ndarray, int, int]:
        """The smooth layers over a box of ground: ``(fields, ci0, cj0)`` lattice origin."""
        s = COARSE_SPACING_M
        ci0 = math.floor(n_min / s) - 1
        cj0 = math.floor(e_min / s) - 1
        rows = math.ceil(n_max / s) + 2 - ci0
        cols = math.ceil(e_max / s) + 2 - cj0
        return coarse_fields(ci0, cj0, rows, cols, self._packed, self.params.seed), ci0, cj0

    def objects_in(self, n_min: float, e_min: float, n_max: float, e_max: float) -> GroundObjects:
        """Every object (and shadow) that may touch the box, in a fixed drawing order."""
        shadow_parts: list[np.ndarray] = []
        body_parts: list[np.ndarray] = []
        for layer, (cell, reach) in enumerate(LAYERS):
            for a in range(
                math.floor((n_min - reach) / cell), math.floor((n_max + reach) / cell) + 1
            ):
                for b in range(
                    math.floor((e_min - reach) / cell), math.floor((e_max + reach) / cell) + 1
                ):
                    sh, bo = self._cell(layer, a, b)
                    shadow_parts.append(sh[_box_mask(sh, n_min, e_min, n_max, e_max)])
                    body_parts.append(bo[_box_mask(bo, n_min, e_min, n_max, e_max)])
        sh = np.concatenate(shadow_parts) if shadow_parts else np.zeros((0, 6))
        bo = np.concatenate(body_parts) if body_parts else np.zeros((0, 15))
        shadows = Capsules(sh[:, 0], sh[:, 1], sh[:, 2], sh[:, 3], sh[:, 4])
        return GroundObjects(shadows, sh[:, 5], _bodies_to_capsules(bo), bo[:, 14].astype(np.int64))

    def _cell(self, layer: int, a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
        key = (layer, a, b)
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        made = _make_cell(self.params, layer, a, b)
        if len(self._cache) >= self._cache_cells:
            self._cache.pop(next(iter(self._cache)))
        self._cache[key] = made
        return made


class _CellBuilder:
    """Collects one cell's objects as packed rows (bodies: 15 columns, shadows: 6)."""

    def __init__(self, params: TerrainParams, rng: np.random.Generator) -> None:
        self.params = params
        self.rng = rng
        self.bodies: list[np.ndarray] = []
        self.shadows: list[np.ndarray] = []

    def segment(
        self, n: np.ndarray, e: np.ndarray, half_len: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        ang = self.rng.uniform(0, math.pi, len(n))
        dn = np.cos(ang) * half_len
        de = np.sin(ang) * half_len
        return n - dn, e - de, n + dn, e + de

    def add(
        self, kind: int, ends: tuple[np.ndarray, ...], r: np.ndarray, col: np.ndarray,
        shade: float, height_m: np.ndarray, strength: float,
        shadow_ends: tuple[np.ndarray, ...] | None = None, shadow_r: np.ndarray | None = None,
    ) -> None:  # fmt: skip
        k = len(r)
        rows = np.empty((k, 15))
        rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3] = ends
        rows[:, 4] = r
        rows[:, 5:8] = col
        rows[:, 8:11] = col
        rows[:, 11] = 0.0
        rows[:, 12] = 1.0
        rows[:, 13] = shade
        rows[:, 14] = kind
        self.bodies.append(rows)
        sh = np.empty((k, 6))
        if shadow_ends is None:
            off = self.params.shadow_offset_ne_m(height_m).reshape(k, 2)
            sh[:, 0] = rows[:, 0] + off[:, 0]
            sh[:, 1] = rows[:, 1] + off[:, 1]
            sh[:, 2] = rows[:, 2] + off[:, 0]
            sh[:, 3] = rows[:, 3] + off[:, 1]
            sh[:, 4] = r * 1.05
        else:
            sh[:, 0], sh[:, 1], sh[:, 2], sh[:, 3] = shadow_ends
            sh[:, 4] = shadow_r if shadow_r is not None else r
        sh[:, 5] = strength
        self.shadows.append(sh)

    def packed(self) -> tuple[np.ndarray, np.ndarray]:
        sh = np.concatenate(self.shadows) if self.shadows else np.zeros((0, 6))
        bo = np.concatenate(self.bodies) if self.bodies else np.zeros((0, 15))
        return sh, bo


_PEBBLES = np.array(
    [[70, 62, 56], [105, 78, 60], [140, 132, 120], [190, 180, 165], [125, 96, 70]], float
)
_ROCKS = np.array([[58, 52, 48], [92, 80, 70], [120, 100, 82], [80, 70, 66]], float)


def _make_cell(params: TerrainParams, layer: int, a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
    cell = LAYERS[layer][0]
    rng = np.random.default_rng(
        [params.seed & 0xFFFFFFFF, 0xCE11 + layer, a & 0xFFFFFFFF, b & 0xFFFFFFFF]
    )
    out = _CellBuilder(params, rng)
    n_base, e_base = a * cell, b * cell
    area = cell * cell

    def points(count: int) -> tuple[np.ndarray, np.ndarray]:
        return n_base + rng.uniform(0, cell, count), e_base + rng.uniform(0, cell, count)

    if layer == 0:
        # Pebbles on the gravel lag: a dense field thinned by the gravel cover.
        count = int(rng.poisson(area * 150.0))
        n, e = points(count)
        u = rng.uniform(size=count)
        keep = (u < _gravel_cover_points(n, e, params)) | (u > 0.993)  # a few strays on sand
        n, e = n[keep], e[keep]
        k = len(n)
        r = np.exp(rng.normal(math.log(0.008), 0.45, k)).clip(0.003, 0.03)
        col = _PEBBLES[rng.integers(0, len(_PEBBLES), k)] * rng.uniform(0.8, 1.15, (k, 1))
        out.add(0, out.segment(n, e, r * rng.uniform(0.0, 0.8, k)), r, col, 0.35, 0.8 * r, 0.35)

        # Dung pellets and seeds: dark, insect-sized ellipses (hard negatives).
        k = int(rng.poisson(area * params.litter_density_per_m2 * 0.3))
        n, e = points(k)
        r = rng.uniform(0.004, 0.009, k)
        col = np.array([60.0, 45.0, 32.0]) * rng.uniform(0.7, 1.4, (k, 1))
        out.add(1, out.segment(n, e, rng.uniform(0.004, 0.012, k)), r, col, 0.3, r, 0.4)

        # Twigs and straw: thin, elongated, insect-sized (hard negatives).
        k = int(rng.poisson(area * params.litter_density_per_m2))
        n, e = points(k)
        r = rng.uniform(0.002, 0.005, k)
        col = np.array([150.0, 125.0, 95.0]) * rng.uniform(0.55, 1.25, (k, 1))
        out.add(2, out.segment(n, e, rng.uniform(0.015, 0.07, k)), r, col, 0.0,
                np.full(k, 0.005), 0.3)  # fmt: skip
        return out.packed()

    # Rocks: more on gravel.
    count = int(rng.poisson(area * params.rock_density_per_m2 * 3.0))
    n, e = points(count)
    keep = rng.uniform(size=count) < (0.25 + 0.75 * _gravel_cover_points(n, e, params))
    n, e = n[keep], e[keep]
    k = len(n)
    r = np.exp(rng.normal(math.log(0.06), 0.6, k)).clip(0.02, 0.35)
    col = _ROCKS[rng.integers(0, len(_ROCKS), k)] * rng.uniform(0.85, 1.15, (k, 1))
    out.add(3, out.segment(n, e, r * rng.uniform(0.1, 0.7, k)), r, col, 0.45, 0.7 * r, 0.5)

    # Dry shrubs: twigs radiating from a crown, each twig casting its own shadow.
    for _ in range(int(rng.poisson(area * params.shrub_density_per_m2))):
        cn, ce = points(1)
        radius = float(rng.uniform(0.2, 1.1))
        twigs = int(rng.integers(25, 80))
        ang = rng.uniform(0, 2 * math.pi, twigs)
        start = rng.uniform(0.0, 0.25, twigs) * radius
        length = rng.uniform(0.4, 1.0, twigs) * radius
        n0 = cn + np.cos(ang) * start
        e0 = ce + np.sin(ang) * start
        bend = ang + rng.normal(0, 0.25, twigs)
        n1 = n0 + np.cos(bend) * length
        e1 = e0 + np.sin(bend) * length
        tr = rng.uniform(0.0025, 0.007, twigs)
        col = (
            np.array([118.0, 98.0, 78.0])
            * rng.uniform(0.75, 1.2)
            * rng.uniform(0.8, 1.2, (twigs, 1))
        )
        height = radius * rng.uniform(0.5, 1.0, twigs)
        # A twig rises from the crown: its shadow starts near the base and stretches.
        tip = params.shadow_offset_ne_m(height).reshape(twigs, 2)
        base = params.shadow_offset_ne_m(height * 0.3).reshape(twigs, 2)
        shadow = (n0 + base[:, 0], e0 + base[:, 1], n1 + tip[:, 0], e1 + tip[:, 1])
        out.add(4, (n0, e0, n1, e1), tr, col, 0.0, height, 0.35, shadow, tr * 1.6)
    return out.packed()


def _gravel_cover_points(n: np.ndarray, e: np.ndarray, params: TerrainParams) -> np.ndarray:
    raw = fbm_points(n, e, 18.0, params.seed + 4, 3)
    t = np.clip((raw - params.gravel_threshold) / 0.08, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)
