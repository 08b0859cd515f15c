"""Labelled tiles (locust / no locust) rendered from many random worlds and poses.

Label rule (what "tile accuracy" means):

- an insect *shows* in a tile when its whole body (its projected capsule, caps included)
  lies inside the tile and it spans at least ``MIN_VISIBLE_LENGTH_PX`` pixels;
- **positive (1)**: at least ``POSITIVE_MIN_INSECTS`` insects show wholly in the tile, each
  at least ``POSITIVE_MIN_LENGTH_PX`` long: locusts are *visibly* there, at a local density
  (3 per ~1.7 m² tile at 30 m) above FAO's "isolated" (< 1 /m²), i.e. the tile is on an
  infested patch (a band or a swarm, or a dense solitarious group); or at least
  ``POSITIVE_DENSE_MIN_INSECTS`` show wholly (of any visible length): a band of young
  hoppers, 1.5-3 px specks each but a dozen or more to the tile;
- **negative (0)**: no part of any insect (body or shadow) reaches into the tile;
- anything else (a few insects, insects cut by the edge, or a few smaller than
  ``POSITIVE_MIN_LENGTH_PX``: a lone camouflaged adult, scattered young hoppers) is
  ambiguous and dropped. See docs/world.md, "Tiles and the label rule".

Each tile also carries an *insect map* (``insect_map``): per 4×4 px cell (the stride of the
FCN's score map), whether a visible insect's centre lies in it, so that training can tell
the network where the locusts of a tile are, not only that they are there.

Tiles come from worlds seeded by ``SeedSequence([TILE_DOMAIN, seed, world_index])``, so tile
sets made with different ``seed`` values share no world, no pose and no insect: train on
one seed and validate on another. Positives are aimed at a random patch (every kind of
patch, dense bands and sparse solitarious adults alike), or with ``aim_phase`` only at the
patches of that phase ("solitary": more examples of the solitarious groups, the tiles a
network misses most); ``hard_negative_fraction`` of the negatives are aimed at a rock, shrub
twig, dung pellet, twig or dark pebble. Aimed sets draw their worlds from a seed stream of
their own (``AIM_DOMAINS``), so they share no world with a set of any seed made without.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import shapely

from flightstack.camera import DEFAULT_CAMERA, R_NADIR_CAM_TO_FRD, Camera
from flightstack.frames import quat_from_euler, quat_to_dcm
from sitl.world.errors import RenderError, WorldError
from sitl.world.locusts import PHASES, LocustPatch
from sitl.world.render import frame_geometry, insect_capsules, render_frame
from sitl.world.terrain import OBJECT_KINDS
from sitl.world.world import World, generate_world

#: Domain tag of the tile generator's seed sequences (frames of flights use other tags).
TILE_DOMAIN = 0x711E5
#: An insect shorter than this in the image does not count as showing (px): a black
#: 3rd-instar hopper (20 mm) is 1.6-2.0 px at 30 m, a dark speck the blur keeps.
MIN_VISIBLE_LENGTH_PX = 1.5
#: A positive tile shows at least this many whole insects ...
POSITIVE_MIN_INSECTS = 3
#: ... each at least this long in the image (px): a 4th-instar hopper (33 mm) or an adult
#: (60-90 mm) at 20-40 m; a 3rd instar (20 mm) is ~2 px at 30 m and does not count ...
POSITIVE_MIN_LENGTH_PX = 3.0
#: ... or at least this many whole insects that show (``MIN_VISIBLE_LENGTH_PX``): a band
#: of 3rd-instar hoppers, 1.5-3 px specks at 20-40 m but a dozen or more to a tile (20 /m²
#: and up over its ~1.7 m²), which no solitarious patch (at most 5 /m²) reaches.
POSITIVE_DENSE_MIN_INSECTS = 12
#: Side of the square world each batch of tiles is drawn from (m).
TILE_WORLD_SIDE_M = 90.0
#: Side (px) of a cell of a tile's insect map: the LocustFCN's score-map stride.
INSECT_MAP_CELL_PX = 4
#: Insect-map values: no insect near, an insect's centre (one that shows), or neither
#: (a cell an insect's body, shadow or blur touches, or next to a centre: not scored).
MAP_EMPTY, MAP_INSECT, MAP_IGNORE = 0, 1, -1
#: Tag appended to the worlds' seed sequences of a set whose positives are aimed at one
#: phase's patches (``render_tiles``' ``aim_phase``): its own stream of worlds.
AIM_DOMAINS = {"solitary": 0x5017, "gregarious": 0x6E6E}

_HARD_KINDS = tuple(OBJECT_KINDS.index(k) for k in ("pellet", "twig", "rock", "shrub", "pebble"))


@dataclass
class TileSet:
    """Tiles, labels and per-tile metadata (one entry per tile in every array)."""

    images: np.ndarray  # (N, tile_px, tile_px, 3) uint8 RGB
    labels: np.ndarray  # (N,) int64, 1 = locust
    world_seed: np.ndarray  # (N,) int64
    altitude_m: np.ndarray
    gsd_m: np.ndarray  # at the tile centre
    tilt_rad: np.ndarray
    yaw_rad: np.ndarray
    insects: np.ndarray  # insects that show wholly in the tile (MIN_VISIBLE_LENGTH_PX)
    patch_id: np.ndarray  # the aimed patch, -1 for negatives
    stage: np.ndarray  # "hopper" | "adult" | "" (negatives)
    phase: np.ndarray  # "solitary" | "gregarious" | ""
    density_per_m2: np.ndarray  # the aimed patch's, 0 for negatives
    negative_kind: np.ndarray  # "desert" | "pebble" | "pellet" | "twig" | "rock" | "shrub" | ""
    centre_ne_m: np.ndarray  # (N, 2) ground under the tile centre, in its world
    insect_map: np.ndarray  # (N, S, S) int8 per INSECT_MAP_CELL_PX cell: MAP_* values
    meta: dict[str, object] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.labels)

    def save(self, path: str | Path) -> None:
        """Write the set to one ``.npz`` file."""
        arrays = {k: v for k, v in self.__dict__.items() if isinstance(v, np.ndarray)}
        np.savez_compressed(Path(path), **arrays)  # type: ignore[arg-type]

    @classmethod
    def load(cls, path: str | Path) -> TileSet:
        try:
            with np.load(Path(path), allow_pickle=False) as data:
                return cls(**{k: data[k] for k in data.files})
        except (OSError, ValueError, TypeError, KeyError) as exc:
            raise WorldError(f"{path}: not a tile set ({exc})") from exc


def render_tiles(
    seed: int,
    count: int,
    tile_px: int = 128,
    positive_fraction: float = 0.5,
    camera: Camera = DEFAULT_CAMERA,
    *,
    altitude_range_m: tuple[float, float] = (20.0, 40.0),
    max_tilt_rad: float = math.radians(8.0),
    hard_negative_fraction: float = 0.5,
    tiles_per_world: int = 48,
    progress: bool = False,
    aim_phase: str | None = None,
) -> TileSet:
    """``count`` labelled tiles, about ``positive_fraction`` of them positive; with
    ``aim_phase`` ("solitary" or "gregarious") the positives are aimed only at patches of
    that phase (the label rule and the negatives as without), from worlds of their own."""
    if count < 0:
        raise WorldError(f"tile count must be >= 0, got {count}")
    if not 8 <= tile_px <= min(camera.image_width_px, camera.image_height_px):
        raise WorldError(f"tile_px must be between 8 and the image size, got {tile_px}")
    if not 0.0 <= positive_fraction <= 1.0:
        raise WorldError(f"positive_fraction must be in [0, 1], got {positive_fraction}")
    if aim_phase is not None and aim_phase not in PHASES:
        raise WorldError(f"aim_phase must be None or one of {PHASES}, got {aim_phase!r}")
    lo, hi = altitude_range_m
    if not 0.5 < lo <= hi:
        raise WorldError(
            f"altitude_range_m must be increasing and above 0.5 m, got {altitude_range_m}"
        )
    images = np.zeros((count, tile_px, tile_px, 3), dtype=np.uint8)
    cells = -(-tile_px // INSECT_MAP_CELL_PX)
    maps = np.zeros((count, cells, cells), dtype=np.int8)
    rows: list[tuple] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=count, unit="tile", desc="tiles")
    world_index = 0
    side = TILE_WORLD_SIDE_M
    area = np.array([[0.0, 0.0], [0.0, side], [side, side], [side, 0.0]])
    tag = [] if aim_phase is None else [AIM_DOMAINS[aim_phase]]
    while len(rows) < count:
        ss = np.random.SeedSequence([TILE_DOMAIN, int(seed) & 0xFFFFFFFF, world_index, *tag])
        world_seed = int(ss.generate_state(1, np.uint32)[0])
        rng = np.random.default_rng(ss)
        world = generate_world(world_seed, area, patch_count=int(rng.integers(5, 9)))
        world_index += 1
        targets = [p for p in world.patches if aim_phase in (None, p.phase)]
        if not targets:
            continue
        shapes = [shapely.Polygon(p.polygon_ne_m).buffer(1.0) for p in world.patches]
        patches_union = shapely.union_all(shapes)
        made = 0
        attempts = 0
        positive = bool(rng.uniform() < positive_fraction)
        while made < tiles_per_world and len(rows) < count and attempts < 4 * tiles_per_world:
            attempts += 1
            tile = _one_tile(rng, world, camera, tile_px, positive, altitude_range_m,
                             max_tilt_rad, hard_negative_fraction, patches_union,
                             targets)  # fmt: skip
            if tile is None:
                continue
            img, insect_map, row = tile
            images[len(rows)] = img
            maps[len(rows)] = insect_map
            rows.append((world_seed, *row))
            made += 1
            # The class is drawn per kept tile, so dropped (ambiguous) positives are
            # retried as positives and the set keeps ``positive_fraction``.
            positive = bool(rng.uniform() < positive_fraction)
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    cols = list(zip(*rows, strict=True)) if rows else [()] * 13
    return TileSet(
        images=images,
        labels=np.array(cols[1], dtype=np.int64),
        world_seed=np.array(cols[0], dtype=np.int64),
        altitude_m=np.array(cols[2], dtype=float),
        gsd_m=np.array(cols[3], dtype=float),
        tilt_rad=np.array(cols[4], dtype=float),
        yaw_rad=np.array(cols[5], dtype=float),
        insects=np.array(cols[6], dtype=np.int64),
        patch_id=np.array(cols[7], dtype=np.int64),
        stage=np.array(cols[8], dtype="<U8"),
        phase=np.array(cols[9], dtype="<U10"),
        density_per_m2=np.array(cols[10], dtype=float),
        negative_kind=np.array(cols[11], dtype="<U8"),
        centre_ne_m=np.array(cols[12], dtype=float).reshape(-1, 2),
        insect_map=maps,
        meta={
            "seed": int(seed),
            "tile_px": tile_px,
            "camera": camera.name,
            **({} if aim_phase is None else {"aim_phase": aim_phase}),
        },
    )


def _one_tile(
    rng: np.random.Generator, world: World, camera: Camera, tile_px: int, positive: bool,
    altitude_range_m: tuple[float, float], max_tilt_rad: float, hard_fraction: float,
    patches_union: shapely.Geometry, targets: list[LocustPatch],
) -> tuple[np.ndarray, np.ndarray, tuple] | None:  # fmt: skip
    altitude = float(rng.uniform(*altitude_range_m))
    yaw = float(rng.uniform(-math.pi, math.pi))
    tilt_dir = rng.uniform(0, 2 * math.pi)
    tilt = float(max_tilt_rad * math.sqrt(rng.uniform()))
    q = quat_from_euler(tilt * math.cos(tilt_dir), tilt * math.sin(tilt_dir), yaw)
    width, height = camera.image_width_px, camera.image_height_px
    u0 = int(rng.integers(0, width - tile_px + 1))
    v0 = int(rng.integers(0, height - tile_px + 1))
    margin = 6 if tile_px > 24 else 0
    tu = u0 + rng.uniform(margin, tile_px - 1 - margin)
    tv = v0 + rng.uniform(margin, tile_px - 1 - margin)

    negative_kind = ""
    patch_id = -1
    if positive:
        patch = targets[int(rng.integers(0, len(targets)))]
        members = np.nonzero(world.insects.patch_id == patch.patch_id)[0]
        if len(members) == 0:
            return None
        i = int(members[rng.integers(0, len(members))])
        target = np.array([world.insects.n_m[i], world.insects.e_m[i]])
        patch_id = patch.patch_id
    else:
        aimed = _negative_target(rng, world, hard_fraction, patches_union)
        if aimed is None:
            return None
        target, negative_kind = aimed
    # Put the vehicle where the ray through (tu, tv) meets the target on the ground.
    ray_cam = np.linalg.inv(camera.intrinsics) @ np.array([tu, tv, 1.0])
    ray = quat_to_dcm(q) @ R_NADIR_CAM_TO_FRD @ ray_cam
    t = altitude / ray[2]
    pos = np.array([target[0] - t * ray[0], target[1] - t * ray[1], -altitude])
    window = (u0, v0, tile_px, tile_px)
    try:
        geo = frame_geometry(camera, pos, q, window)
    except RenderError:
        return None
    shown, touched, insect_map = _insects_in_tile(world, geo, tile_px)
    if positive and not is_positive(shown):
        return None
    if not positive and touched:
        return None
    img = render_frame(world, camera, pos, q, rng, window=window)
    centre = geo.h_img_to_ground @ np.array([u0 + tile_px / 2 - 0.5, v0 + tile_px / 2 - 0.5, 1])
    centre = centre[:2] / centre[2]
    gsd = altitude / ray[2] * ray_cam[2] / np.linalg.norm(ray_cam) / camera.intrinsics[0, 0]
    if positive:
        p = world.patches[patch_id]
        info = (1, altitude, gsd, tilt, yaw, shown[0], patch_id, p.stage, p.phase,
                p.density_per_m2, "", centre)  # fmt: skip
    else:
        info = (0, altitude, gsd, tilt, yaw, 0, -1, "", "", 0.0, negative_kind, centre)
    return img, insect_map, info


def is_positive(shown: tuple[int, int]) -> bool:
    """The label rule on (insects that show wholly, those of them that count)."""
    visible, counting = shown
    return counting >= POSITIVE_MIN_INSECTS or visible >= POSITIVE_DENSE_MIN_INSECTS


def _insects_in_tile(  # type: ignore[no-untyped-def]
    world: World, geo, tile_px: int
) -> tuple[tuple[int, int], bool, np.ndarray]:
    """(insects that show wholly in the tile, those at ``POSITIVE_MIN_LENGTH_PX`` or more),
    whether any insect touches it, and the tile's insect map (``insect_map``)."""
    cells = -(-tile_px // INSECT_MAP_CELL_PX)
    bodies, shadows = insect_capsules(world, geo)
    if len(bodies) == 0:
        return (0, 0), False, np.zeros((cells, cells), dtype=np.int8)
    u0, v0, s = geo.project(bodies.n0, bodies.e0)
    u1, v1, _ = geo.project(bodies.n1, bodies.e1)
    r = bodies.radius_m * s
    su0, sv0, _ = geo.project(shadows.n0, shadows.e0)
    su1, sv1, _ = geo.project(shadows.n1, shadows.e1)
    lo_u = np.minimum.reduce([u0, u1, su0, su1]) - r - 1.5
    hi_u = np.maximum.reduce([u0, u1, su0, su1]) + r + 1.5
    lo_v = np.minimum.reduce([v0, v1, sv0, sv1]) - r - 1.5
    hi_v = np.maximum.reduce([v0, v1, sv0, sv1]) + r + 1.5
    # Reach of the lens blur included (1.5 px), pixel centres at 0 .. tile_px - 1.
    edge = tile_px - 0.5
    touched = (hi_u > -0.5) & (lo_u < edge) & (hi_v > -0.5) & (lo_v < edge)
    length = np.hypot(u1 - u0, v1 - v0) + 2 * r
    inside = (
        (np.minimum(u0, u1) - r >= -0.5) & (np.maximum(u0, u1) + r <= edge)
        & (np.minimum(v0, v1) - r >= -0.5) & (np.maximum(v0, v1) + r <= edge)
    )  # fmt: skip
    counting = int(np.count_nonzero(inside & (length >= POSITIVE_MIN_LENGTH_PX)))
    visible = inside & (length >= MIN_VISIBLE_LENGTH_PX)
    centres = (0.5 * (u0 + u1)[visible], 0.5 * (v0 + v1)[visible])
    boxes = (lo_u[touched], lo_v[touched], hi_u[touched], hi_v[touched])
    shown = (int(np.count_nonzero(visible)), counting)
    return shown, bool(np.any(touched)), insect_map(cells, centres, boxes)


def insect_map(
    cells: int,
    centres_uv: tuple[np.ndarray, np.ndarray],
    boxes_uv: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
) -> np.ndarray:
    """A tile's (cells, cells) int8 map: ``MAP_INSECT`` where a visible insect's centre
    lies, ``MAP_IGNORE`` on the cells around it and on any cell an insect's box (body,
    shadow, blur) touches, ``MAP_EMPTY`` elsewhere. A cell covers pixels
    ``[INSECT_MAP_CELL_PX·i, INSECT_MAP_CELL_PX·(i + 1))``; centres are at pixel centres."""
    out = np.zeros((cells, cells), dtype=np.int8)
    c = INSECT_MAP_CELL_PX

    def cell(x: np.ndarray) -> np.ndarray:
        return np.clip(np.floor((x + 0.5) / c).astype(np.int64), 0, cells - 1)

    lo_u, lo_v, hi_u, hi_v = (cell(x) for x in boxes_uv)
    for a, b, d, e in zip(lo_v, lo_u, hi_v, hi_u, strict=True):
        out[a : d + 1, b : e + 1] = MAP_IGNORE
    cu, cv = (cell(x) for x in centres_uv)
    for i, j in zip(cv, cu, strict=True):
        block = out[max(i - 1, 0) : i + 2, max(j - 1, 0) : j + 2]
        block[block == MAP_EMPTY] = MAP_IGNORE
    out[cv, cu] = MAP_INSECT
    return out


def _negative_target(
    rng: np.random.Generator, world: World, hard_fraction: float, patches_union: shapely.Geometry
) -> tuple[np.ndarray, str] | None:
    n_min, e_min = world.area_ne_m.min(axis=0)
    n_max, e_max = world.area_ne_m.max(axis=0)
    point = np.array([rng.uniform(n_min, n_max), rng.uniform(e_min, e_max)])
    kind = "desert"
    if rng.uniform() < hard_fraction:
        objs = world.terrain.objects_in(point[0] - 3, point[1] - 3, point[0] + 3, point[1] + 3)
        want = _HARD_KINDS[int(rng.integers(0, len(_HARD_KINDS)))]
        idx = np.nonzero(objs.kinds == want)[0]
        if len(idx):
            j = int(idx[rng.integers(0, len(idx))])
            b = objs.bodies
            point = np.array([0.5 * (b.n0[j] + b.n1[j]), 0.5 * (b.e0[j] + b.e1[j])])
            kind = OBJECT_KINDS[want]
    if shapely.contains_xy(patches_union, point[0], point[1]):
        return None
    return point, kind
