"""Locust detection on survey frames: tile, classify, geolocate, merge into patches.

The chain (reference notes survey_locust.md §3): cut each frame into 128×128 tiles (the
CNN's input, thesis §5.5.2), classify them in batches, and send each positive tile's
centre pixel through the pinhole model and the pose at capture to the flat ground
(pixel → ray K⁻¹[u, v, 1]ᵀ → NED through the nadir mount and ``q_frd_to_ned`` → ground
plane), as ``flightstack.camera.ground_points_ned`` does. A tile's ground footprint is its
four corners projected the same way. Overlapping frames see the same patch: footprints of
positive tiles that touch (within ``link_m``) are merged into one infested-area polygon.

Support: a merged area is reported as a patch only when at least ``MIN_SUPPORT_TILES``
positive tiles make it, i.e. two adjacent positive tiles of one frame or the same ground
seen positive in two frames (overlapping tiles of different frames link the same way), and
one of them is sure (``MIN_PEAK_CONFIDENCE``): hysteresis thresholding as in Canny's edge
detector, a confident seed grown through the tiles above the decision threshold. Other
areas are *point detections* (``point_detections``): kept, with half their best tile's
confidence, but not patches; most are isolated false positives (in the default survey
every true patch had a tile of 0.96 or more, every false area none above 0.7).

Density per patch: the CNN is binary, so the number of insects comes from the pixels of
its positive tiles: dark or saturated compact blobs of locust size against the local
ground, counted per tile, less the same count on the frame's negative tiles (the ground's
own pebbles and dung), divided by the tile's ground area. A coarse estimate for FAO's
density classes, not a census.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.ops import unary_union

from flightstack.camera import DEFAULT_CAMERA, Camera, ground_points_ned
from flightstack.geodetic import DEFAULT_HOME, Home, geodetic_to_ned, ned_to_geodetic
from mission.classifier import DEFAULT_BATCH, Classifier, load_image
from mission.cnn import INPUT_PX
from mission.errors import CnnError, DetectionError

#: Positive footprints closer than this (m) belong to one patch.
DEFAULT_LINK_M = 0.5
#: Positive tiles an area needs before it is reported as a patch.
MIN_SUPPORT_TILES = 2
#: The confidence one of them needs (the module's notes).
MIN_PEAK_CONFIDENCE = 0.9
#: Confidence of an unsupported (point) detection, relative to its tile's.
POINT_CONFIDENCE_FACTOR = 0.5


@dataclass(frozen=True)
class FramePose:
    """The pose of the camera's vehicle when a frame was taken (estimated, as flown)."""

    image_index: int
    time_usec: int
    position_ned_m: np.ndarray
    q_frd_to_ned: np.ndarray

    def __post_init__(self) -> None:
        p = np.asarray(self.position_ned_m, dtype=float)
        q = np.asarray(self.q_frd_to_ned, dtype=float)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise DetectionError(f"frame {self.image_index}: bad position_ned_m {p.tolist()}")
        if q.shape != (4,) or not np.isfinite(q).all() or abs(np.linalg.norm(q) - 1.0) > 1e-3:
            raise DetectionError(f"frame {self.image_index}: bad q_frd_to_ned {q.tolist()}")
        object.__setattr__(self, "position_ned_m", p)
        object.__setattr__(self, "q_frd_to_ned", q / np.linalg.norm(q))


def _field(record: Any, *names: str) -> Any:
    for name in names:
        if isinstance(record, dict) and name in record:
            return record[name]
        if hasattr(record, name):
            return getattr(record, name)
    return None


def pose_from_record(record: Any, home: Home = DEFAULT_HOME) -> FramePose:
    """The estimated pose in a capture record (CaptureRecord, dict or decoded MAVLink).

    ``position_ned_m`` is used when present; otherwise the position comes from
    ``lat_deg``/``lon_deg`` and ``relative_alt_m`` (height above home, as
    CAMERA_IMAGE_CAPTURED's ``relative_alt``), falling back to ``alt_msl_m``.
    """
    index = _field(record, "image_index")
    if index is None:
        raise DetectionError(f"capture record {record!r}: no image_index")
    q = _field(record, "q_frd_to_ned", "q")
    if q is None:
        raise DetectionError(f"frame {index}: capture record has no attitude quaternion")
    position = _field(record, "position_ned_m")
    if position is None:
        lat, lon = _field(record, "lat_deg"), _field(record, "lon_deg")
        if lat is None or lon is None:
            raise DetectionError(f"frame {index}: capture record has no position")
        rel = _field(record, "relative_alt_m")
        alt = home.alt_m + float(rel) if rel is not None else _field(record, "alt_msl_m")
        if alt is None:
            raise DetectionError(f"frame {index}: capture record has no altitude")
        try:
            position = geodetic_to_ned(float(lat), float(lon), float(alt), home)
        except ValueError as exc:
            raise DetectionError(f"frame {index}: {exc}") from None
    # UTC when the camera knows it (dates the FAO records), else time since boot.
    time_usec = _field(record, "time_utc_usec") or _field(record, "time_usec") or 0
    return FramePose(int(index), int(time_usec), np.asarray(position, float), np.asarray(q))


@dataclass(frozen=True)
class TileDetection:
    """One positive tile: where it is in its frame and on the ground."""

    image_index: int
    file: str
    time_usec: int
    bbox_px: tuple[int, int, int, int]  # u0, v0, u1, v1 (exclusive)
    confidence: float
    ground_ne_m: tuple[float, float]
    footprint_ne_m: tuple[tuple[float, float], ...]
    lat_deg: float
    lon_deg: float
    gsd_m: float
    height_agl_m: float
    insects: int

    def footprint(self) -> Polygon:
        return Polygon([(n, e) for n, e in self.footprint_ne_m])

    def to_json(self) -> dict[str, Any]:
        return {
            "image_index": self.image_index,
            "file": self.file,
            "time_usec": self.time_usec,
            "bbox_px": list(self.bbox_px),
            "confidence": round(self.confidence, 5),
            "ground_ne_m": [round(v, 3) for v in self.ground_ne_m],
            "footprint_ne_m": [[round(n, 3), round(e, 3)] for n, e in self.footprint_ne_m],
            "lat_deg": round(self.lat_deg, 8),
            "lon_deg": round(self.lon_deg, 8),
            "gsd_m": round(self.gsd_m, 5),
            "height_agl_m": round(self.height_agl_m, 3),
            "insects": self.insects,
        }

    @classmethod
    def from_json(cls, raw: dict[str, Any]) -> TileDetection:
        return cls(
            image_index=int(raw["image_index"]),
            file=str(raw["file"]),
            time_usec=int(raw["time_usec"]),
            bbox_px=tuple(int(v) for v in raw["bbox_px"]),  # type: ignore[arg-type]
            confidence=float(raw["confidence"]),
            ground_ne_m=(float(raw["ground_ne_m"][0]), float(raw["ground_ne_m"][1])),
            footprint_ne_m=tuple((float(n), float(e)) for n, e in raw["footprint_ne_m"]),
            lat_deg=float(raw["lat_deg"]),
            lon_deg=float(raw["lon_deg"]),
            gsd_m=float(raw["gsd_m"]),
            height_agl_m=float(raw["height_agl_m"]),
            insects=int(raw["insects"]),
        )


@dataclass
class FrameResult:
    """Everything one frame produced: its detections and its ground footprint."""

    pose: FramePose
    file: str
    tiles: int
    detections: list[TileDetection]
    footprint_ne_m: tuple[tuple[float, float], ...]
    seconds: float = 0.0


@dataclass
class Patch:
    """Merged positive tiles: one infested area, with an estimated density."""

    patch_id: int
    polygon_ne_m: Polygon
    detections: list[TileDetection] = field(default_factory=list)
    #: False for a point detection (too few tiles, or none sure: the module's notes).
    supported: bool = True

    @property
    def support(self) -> int:
        """Positive tiles behind the area (all frames)."""
        return len(self.detections)

    @property
    def area_m2(self) -> float:
        return float(self.polygon_ne_m.area)

    @property
    def centroid_ne_m(self) -> tuple[float, float]:
        c = self.polygon_ne_m.centroid
        return float(c.x), float(c.y)

    @property
    def frames(self) -> list[int]:
        return sorted({d.image_index for d in self.detections})

    @property
    def confidence(self) -> float:
        best = float(max(d.confidence for d in self.detections))
        return best if self.supported else POINT_CONFIDENCE_FACTOR * best

    @property
    def density_per_m2(self) -> float:
        """Insects counted per m² of positive-tile ground, averaged over the tiles."""
        densities = [d.insects / max((d.gsd_m * INPUT_PX) ** 2, 1e-9) for d in self.detections]
        return float(np.mean(densities)) if densities else 0.0

    @property
    def first_time_usec(self) -> int:
        return min(d.time_usec for d in self.detections)


def tile_origins(width_px: int, height_px: int, tile_px: int = INPUT_PX) -> np.ndarray:
    """Top-left corners (K, 2) of tiles covering the frame; the last row/column is flush
    with the edge, overlapping its neighbour, so no strip goes unexamined."""
    if width_px < tile_px or height_px < tile_px:
        raise DetectionError(f"frame {width_px}×{height_px} px is smaller than one {tile_px} tile")

    def starts(size: int) -> list[int]:
        s = list(range(0, size - tile_px + 1, tile_px))
        if s[-1] + tile_px < size:
            s.append(size - tile_px)
        return s

    return np.array([(u, v) for v in starts(height_px) for u in starts(width_px)], dtype=np.int64)


def cut_tiles(frame: np.ndarray, origins: np.ndarray, tile_px: int = INPUT_PX) -> np.ndarray:
    """Tiles (K, tile, tile, 3) of ``frame`` at ``origins`` (u, v)."""
    windows = np.lib.stride_tricks.sliding_window_view(frame, (tile_px, tile_px, 3))
    return np.ascontiguousarray(windows[origins[:, 1], origins[:, 0], 0])


def count_blobs(tile: np.ndarray, gsd_m: float) -> int:
    """Compact blobs of locust size that stand out from the tile's ground (see module doc).

    Locusts are 2–9 cm long (hoppers to adults, FAO pocket book): blobs of 0.5 to 100 cm²
    count, each as one insect (touching insects merge, which the litter of the ground
    roughly offsets; calibrated on training tiles, docs/detection.md).
    """
    lab = cv2.cvtColor(tile, cv2.COLOR_RGB2LAB).astype(np.float32)
    lightness = lab[:, :, 0]
    chroma = np.hypot(lab[:, :, 1] - 128.0, lab[:, :, 2] - 128.0)
    mask = (lightness < np.median(lightness) - 35.0) | (chroma > np.median(chroma) + 25.0)
    _, _, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    area_m2 = stats[1:, cv2.CC_STAT_AREA] * gsd_m * gsd_m
    return int(np.count_nonzero((area_m2 >= 0.5e-4) & (area_m2 <= 1e-2)))


#: Negative tiles per frame whose blobs measure the ground's own litter (pebbles, dung).
BACKGROUND_SAMPLES = 16


def _quad(points: np.ndarray) -> tuple[tuple[float, float], ...]:
    return tuple((float(p[0]), float(p[1])) for p in points)


class FrameDetector:
    """Classify the tiles of one frame and geolocate the positive ones."""

    def __init__(
        self,
        classifier: Classifier,
        camera: Camera = DEFAULT_CAMERA,
        home: Home = DEFAULT_HOME,
        ground_down_m: float = 0.0,
        threshold: float | None = None,
        batch: int = DEFAULT_BATCH,
    ) -> None:
        if threshold is None:
            threshold = classifier.metadata.decision_threshold
        if not 0.0 < threshold < 1.0:
            raise DetectionError(f"threshold must be in (0, 1), got {threshold}")
        self.classifier = classifier
        self.camera = camera
        self.home = home
        self.ground_down_m = ground_down_m
        self.threshold = threshold
        self.batch = batch

    def detect(self, frame: np.ndarray, pose: FramePose, file: str = "") -> FrameResult:
        """Detections in ``frame`` (H, W, 3) uint8 RGB taken at ``pose``."""
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise DetectionError(f"{file or 'frame'}: expected (H, W, 3) uint8, got {frame.shape}")
        h, w = frame.shape[:2]
        if (w, h) != (self.camera.image_width_px, self.camera.image_height_px):
            raise DetectionError(
                f"{file or 'frame'}: {w}×{h} px, camera {self.camera.name!r} takes "
                f"{self.camera.image_width_px}×{self.camera.image_height_px}"
            )
        height_agl = self.ground_down_m - float(pose.position_ned_m[2])
        if height_agl <= 0.0:
            raise DetectionError(f"{file or 'frame'}: camera is not above the ground")
        origins = tile_origins(w, h)
        probs = self.classifier.predict_tiles(cut_tiles(frame, origins), self.batch)
        corners_px = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]])
        frame_ground = self._ground(pose, corners_px)
        positive = np.flatnonzero(probs >= self.threshold)
        detections: list[TileDetection] = []
        if len(positive):
            litter_per_px = self._litter_per_px(frame, origins, probs, pose)
            half = (INPUT_PX - 1) / 2.0
            o = origins[positive].astype(float)
            centres = self._ground(pose, o + half)
            # Tile edges sit half a pixel outside the outermost pixel centres.
            offsets = np.array(
                [
                    [-0.5, -0.5],
                    [INPUT_PX - 0.5, -0.5],
                    [INPUT_PX - 0.5, INPUT_PX - 0.5],
                    [-0.5, INPUT_PX - 0.5],
                ]
            )
            quads = self._ground(pose, (o[:, None, :] + offsets[None]).reshape(-1, 2))
            quads = quads.reshape(len(positive), 4, 2)
            for k, idx in enumerate(positive):
                if not np.isfinite(centres[k]).all() or not np.isfinite(quads[k]).all():
                    continue
                n, e = float(centres[k, 0]), float(centres[k, 1])
                lat, lon, _ = ned_to_geodetic(np.array([n, e, self.ground_down_m]), self.home)
                u0, v0 = (int(x) for x in origins[idx])
                side_m = math.sqrt(max(Polygon(quads[k]).area, 1e-12))
                gsd = side_m / INPUT_PX
                tile = frame[v0 : v0 + INPUT_PX, u0 : u0 + INPUT_PX]
                insects = count_blobs(tile, gsd) - litter_per_px * INPUT_PX**2
                detections.append(
                    TileDetection(
                        image_index=pose.image_index,
                        file=file,
                        time_usec=pose.time_usec,
                        bbox_px=(u0, v0, u0 + INPUT_PX, v0 + INPUT_PX),
                        confidence=float(probs[idx]),
                        ground_ne_m=(n, e),
                        footprint_ne_m=_quad(quads[k]),
                        lat_deg=lat,
                        lon_deg=lon,
                        gsd_m=gsd,
                        height_agl_m=height_agl,
                        insects=max(0, round(insects)),
                    )
                )
        return FrameResult(pose, file, len(origins), detections, _quad(frame_ground))

    def _litter_per_px(
        self, frame: np.ndarray, origins: np.ndarray, probs: np.ndarray, pose: FramePose
    ) -> float:
        """Blobs per pixel on this frame's negative tiles: the ground's look-alikes."""
        negative = np.flatnonzero(probs < self.threshold)
        if len(negative) == 0:
            return 0.0
        pick = negative[np.linspace(0, len(negative) - 1, BACKGROUND_SAMPLES).astype(int)]
        gsd = self.camera.gsd_m(self.ground_down_m - float(pose.position_ned_m[2]))
        counts = [
            count_blobs(frame[v : v + INPUT_PX, u : u + INPUT_PX], gsd)
            for u, v in origins[np.unique(pick)]
        ]
        return float(np.median(counts)) / INPUT_PX**2

    def _ground(self, pose: FramePose, pixels_uv: np.ndarray) -> np.ndarray:
        pts = ground_points_ned(
            self.camera, pose.position_ned_m, pose.q_frd_to_ned, pixels_uv, self.ground_down_m
        )
        return pts[:, :2]


def split_detections(
    detections: Sequence[TileDetection],
    link_m: float = DEFAULT_LINK_M,
    min_support: int = MIN_SUPPORT_TILES,
    min_peak: float = MIN_PEAK_CONFIDENCE,
) -> tuple[list[Patch], list[Patch]]:
    """Merge positive-tile footprints that overlap or lie within ``link_m`` into areas:
    (patches, point detections), each numbered from 1 in order of first detection.

    The polygon of an area is the union of its tiles' footprints (the infested area as the
    camera resolved it). Areas of at least ``min_support`` positive tiles, one of at least
    ``min_peak`` confidence, are patches (see the module's notes); the others are point
    detections (``supported`` False, half their best tile's confidence).
    """
    patches: list[Patch] = []
    points: list[Patch] = []
    for group in _merge_groups(detections, link_m):
        kind = patches if _is_patch(group, min_support, min_peak) else points
        kind.append(group)
        group.patch_id = len(kind)
    for point in points:
        point.supported = False
    return patches, points


def merge_detections(
    detections: Sequence[TileDetection],
    link_m: float = DEFAULT_LINK_M,
    min_support: int = MIN_SUPPORT_TILES,
    min_peak: float = MIN_PEAK_CONFIDENCE,
) -> list[Patch]:
    """The patches of ``split_detections``."""
    return split_detections(detections, link_m, min_support, min_peak)[0]


def point_detections(
    detections: Sequence[TileDetection],
    link_m: float = DEFAULT_LINK_M,
    min_support: int = MIN_SUPPORT_TILES,
    min_peak: float = MIN_PEAK_CONFIDENCE,
) -> list[Patch]:
    """The point detections of ``split_detections``."""
    return split_detections(detections, link_m, min_support, min_peak)[1]


def _is_patch(group: Patch, min_support: int, min_peak: float) -> bool:
    return group.support >= min_support and max(d.confidence for d in group.detections) >= min_peak


def _merge_groups(detections: Sequence[TileDetection], link_m: float) -> list[Patch]:
    """Every linked group of positive tiles, in order of first detection."""
    if not detections:
        return []
    footprints = [d.footprint() for d in detections]
    grown = unary_union([f.buffer(link_m / 2.0, join_style="mitre") for f in footprints])
    parts = list(getattr(grown, "geoms", [grown]))
    tree = shapely.STRtree(parts)
    members: dict[int, list[int]] = {}
    centres = shapely.points([d.ground_ne_m for d in detections])
    for k, centre in enumerate(centres):
        hits = tree.query(centre, predicate="intersects")
        part = int(hits[0]) if len(hits) else int(tree.nearest(centre))
        members.setdefault(part, []).append(k)
    patches = []
    order = sorted(
        members,
        key=lambda p: min((detections[k].time_usec, detections[k].image_index) for k in members[p]),
    )
    for patch_id, part in enumerate(order, start=1):
        ks = members[part]
        polygon = unary_union([footprints[k] for k in ks])
        if polygon.geom_type != "Polygon":
            # Tiles linked across a gap narrower than link_m: bridge it, keep one outline.
            polygon = polygon.buffer(link_m / 2.0, join_style="mitre").buffer(
                -link_m / 2.0, join_style="mitre"
            )
            if polygon.geom_type != "Polygon":
                polygon = polygon.convex_hull
        patches.append(Patch(patch_id, polygon, [detections[k] for k in ks]))
    return patches


class FrameSink(Protocol):
    """Where finished frames go as soon as they are done (``detections_io.DetectionLog``)."""

    def frame_done(self, result: FrameResult) -> None: ...

    def frame_failed(self, image_index: int, file: str, error: str) -> None: ...


def frame_path(record: Any, frames_dir: Path | None) -> Path:
    """The image file a capture record names (``file``, ``file_name`` or a file URL)."""
    name = _field(record, "file", "file_name", "filename", "file_url")
    if not name:
        raise DetectionError(f"frame {_field(record, 'image_index')}: record names no file")
    text = str(name)
    if text.startswith("file://"):
        text = text[len("file://") :]
    path = Path(text)
    if not path.is_absolute() and frames_dir is not None:
        path = frames_dir / path
    return path


class OnlineDetector:
    """Detect as captures arrive (CAMERA_IMAGE_CAPTURED-like records), during flight.

    ``add_frame(record)`` reads the frame the record names, classifies and geolocates it,
    hands the result to ``sink`` at once (durable), and returns the new detections. A
    frame that cannot be read or processed is reported to ``sink`` and to ``failures``;
    it returns no detections and never disturbs other frames' results.
    """

    def __init__(
        self,
        detector: FrameDetector,
        frames_dir: str | Path | None = None,
        sink: FrameSink | None = None,
    ) -> None:
        self.detector = detector
        self.frames_dir = Path(frames_dir) if frames_dir is not None else None
        self.sink = sink
        self.results: list[FrameResult] = []
        self.failures: list[tuple[int, str, str]] = []
        self.tiles = 0
        self.classify_seconds = 0.0

    def add_frame(self, record: Any) -> list[TileDetection]:
        index = _field(record, "image_index")
        file = ""
        try:
            file = str(frame_path(record, self.frames_dir))
            pose = pose_from_record(record, self.detector.home)
            image = load_image(file)
            started = time.perf_counter()
            result = self.detector.detect(image, pose, Path(file).name)
            result.seconds = time.perf_counter() - started
        except CnnError as exc:
            self.failures.append((int(index) if index is not None else -1, file, str(exc)))
            if self.sink is not None:
                self.sink.frame_failed(self.failures[-1][0], file, str(exc))
            return []
        self.results.append(result)
        self.tiles += result.tiles
        self.classify_seconds += result.seconds
        if self.sink is not None:
            self.sink.frame_done(result)
        return result.detections

    @property
    def detections(self) -> list[TileDetection]:
        return [d for r in self.results for d in r.detections]

    def patches(self, link_m: float = DEFAULT_LINK_M) -> list[Patch]:
        return merge_detections(self.detections, link_m)
