"""Detection outputs: a durable per-frame log, GeoJSON, an eLocust3-style CSV, KML, a map.

- ``detections.jsonl``: one line per processed (or failed) frame, flushed and fsynced as
  soon as the frame is done, so a crash or a bad frame loses no other frame's results;
  ``read_log`` rebuilds everything else from it.
- ``detections.geojson`` (RFC 7946: WGS-84, [lon, lat], counter-clockwise exterior rings,
  7 decimals): a Point per positive tile (confidence, frame, time) and a Polygon per
  merged infested area (area, estimated density, FAO classes); the survey path as a
  LineString (reference notes survey_locust.md §3 "Output").
- ``detections.csv``: one record per infested area in the spirit of FAO eLocust3 (date,
  time, latitude, longitude, stage, density class, area; survey_locust.md §2).
- ``detections.kml`` and ``detections_map.png``.

FAO classes (FAO locust glossary; defined once in ``sitl.world.locusts``): density isolated
< 25 /ha ≤ scattered ≤ 500 /ha < group; band size very small ≤ 25 m², small ≤ 2 500 m²,
medium ≤ 10 ha, large ≤ 50 ha, else very large.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape

import numpy as np
from matplotlib.figure import Figure
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from flightstack.files import append_line_durably, write_atomically
from flightstack.geodetic import DEFAULT_HOME, Home, ned_to_geodetic
from mission.detection import FramePose, FrameResult, Patch, TileDetection
from sitl.world.locusts import fao_band_size_class, fao_density_class

LOG_NAME = "detections.jsonl"
GEOJSON_NAME = "detections.geojson"
CSV_NAME = "detections.csv"
KML_NAME = "detections.kml"
MAP_NAME = "detections_map.png"
#: Times below this (µs) are time since boot, not UTC: 2001-09-09 in µs since 1970.
_UTC_EPOCH_MIN_USEC = 10**15
#: Attitude error assumed for ``err_m`` (rad): the EKF's ~0.5° (survey_locust.md §3).
_ATTITUDE_SIGMA_RAD = math.radians(0.5)


def utc_text(time_usec: int) -> tuple[str, str]:
    """``(date, time)`` in UTC, or ``("", "T+s.sss")`` for a time since boot."""
    if time_usec >= _UTC_EPOCH_MIN_USEC:
        t = datetime.fromtimestamp(time_usec / 1e6, tz=UTC)
        return t.strftime("%Y-%m-%d"), t.strftime("%H:%M:%S.%f")[:-3]
    return "", f"T+{time_usec / 1e6:.3f}"


def err_m(detection: TileDetection) -> float:
    """1-σ ground error (m): pointing error at this height and half a tile of quantisation."""
    pointing = detection.height_agl_m * math.tan(_ATTITUDE_SIGMA_RAD)
    quantisation = detection.gsd_m * 128 / math.sqrt(12.0)
    return math.hypot(pointing, quantisation)


@dataclass
class FrameFailure:
    image_index: int
    file: str
    error: str


class DetectionLog:
    """The durable per-frame log (``detections.jsonl``), written as frames finish."""

    def __init__(self, out_dir: str | os.PathLike[str], append: bool = False) -> None:
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.path = self.out_dir / LOG_NAME
        self._handle = self.path.open("a" if append else "w", encoding="utf-8")

    def frame_done(self, result: FrameResult) -> None:
        p = result.pose
        record = {
            "kind": "frame",
            "image_index": p.image_index,
            "file": result.file,
            "time_usec": p.time_usec,
            "position_ned_m": [round(float(v), 4) for v in p.position_ned_m],
            "q_frd_to_ned": [round(float(v), 7) for v in p.q_frd_to_ned],
            "tiles": result.tiles,
            "seconds": round(result.seconds, 4),
            "footprint_ne_m": [[round(n, 3), round(e, 3)] for n, e in result.footprint_ne_m],
            "detections": [d.to_json() for d in result.detections],
        }
        append_line_durably(self._handle, json.dumps(record))

    def frame_failed(self, image_index: int, file: str, error: str) -> None:
        record = {"kind": "error", "image_index": image_index, "file": file, "error": error}
        append_line_durably(self._handle, json.dumps(record))

    def close(self) -> None:
        self._handle.close()

    def __enter__(self) -> DetectionLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class LogContents:
    frames: list[FrameResult] = field(default_factory=list)
    failures: list[FrameFailure] = field(default_factory=list)

    @property
    def detections(self) -> list[TileDetection]:
        return [d for f in self.frames for d in f.detections]


def read_log(path: str | os.PathLike[str]) -> LogContents:
    """Frames and failures of a log; a torn last line (a crash mid-write) is skipped."""
    out = LogContents()
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        try:
            raw = json.loads(line)
        except json.JSONDecodeError:
            continue
        if raw.get("kind") == "error":
            out.failures.append(FrameFailure(raw["image_index"], raw["file"], raw["error"]))
            continue
        pose = FramePose(
            raw["image_index"],
            raw["time_usec"],
            np.array(raw["position_ned_m"]),
            np.array(raw["q_frd_to_ned"]),
        )
        out.frames.append(
            FrameResult(
                pose,
                raw["file"],
                raw["tiles"],
                [TileDetection.from_json(d) for d in raw["detections"]],
                tuple((float(n), float(e)) for n, e in raw["footprint_ne_m"]),
                raw.get("seconds", 0.0),
            )
        )
    return out


def _lonlat_ring(coords_ne: Iterable[tuple[float, float]], home: Home) -> list[list[float]]:
    ring = []
    for n, e in coords_ne:
        lat, lon, _ = ned_to_geodetic(np.array([n, e, 0.0]), home)
        ring.append([round(lon, 7), round(lat, 7)])
    return ring


def _polygon_lonlat(polygon_ne: Polygon, home: Home) -> list[list[list[float]]]:
    # Counter-clockwise in (east, north) is counter-clockwise in (lon, lat).
    en = orient(Polygon([(e, n) for n, e in polygon_ne.exterior.coords]), sign=1.0)
    rings = [_lonlat_ring([(n, e) for e, n in en.exterior.coords], home)]
    for hole in polygon_ne.interiors:
        h = orient(Polygon([(e, n) for n, e in hole.coords]), sign=1.0).exterior.coords
        rings.append(_lonlat_ring(list(reversed([(n, e) for e, n in h])), home))
    return rings


def patch_properties(patch: Patch) -> dict[str, Any]:
    date, time = utc_text(patch.first_time_usec)
    density = patch.density_per_m2
    return {
        "kind": "infested_area",
        "patch_id": patch.patch_id,
        "area_m2": round(patch.area_m2, 2),
        "density_per_m2": round(density, 2),
        "density_class": fao_density_class(density),
        "band_size_class": fao_band_size_class(patch.area_m2),
        "confidence": round(patch.confidence, 4),
        "detections": len(patch.detections),
        "frames": patch.frames,
        "date": date,
        "time": time,
        "centroid_ne_m": [round(v, 3) for v in patch.centroid_ne_m],
    }


def geojson_document(
    frames: Sequence[FrameResult], patches: Sequence[Patch], home: Home = DEFAULT_HOME
) -> dict[str, Any]:
    patch_of = {id(d): p.patch_id for p in patches for d in p.detections}
    features: list[dict[str, Any]] = []
    for frame in frames:
        for d in frame.detections:
            date, time = utc_text(d.time_usec)
            features.append(
                {
                    "type": "Feature",
                    "geometry": {
                        "type": "Point",
                        "coordinates": [round(d.lon_deg, 7), round(d.lat_deg, 7)],
                    },
                    "properties": {
                        "kind": "detection",
                        "confidence": round(d.confidence, 4),
                        "frame": d.image_index,
                        "file": d.file,
                        "time_usec": d.time_usec,
                        "date": date,
                        "time": time,
                        "bbox_px": list(d.bbox_px),
                        "gsd_cm": round(100 * d.gsd_m, 3),
                        "alt_agl_m": round(d.height_agl_m, 2),
                        "err_m": round(err_m(d), 2),
                        "insects": d.insects,
                        "patch_id": patch_of.get(id(d)),
                    },
                }
            )
    for patch in patches:
        features.append(
            {
                "type": "Feature",
                "geometry": {
                    "type": "Polygon",
                    "coordinates": _polygon_lonlat(patch.polygon_ne_m, home),
                },
                "properties": patch_properties(patch),
            }
        )
    if frames:
        path = [(float(f.pose.position_ned_m[0]), float(f.pose.position_ned_m[1])) for f in frames]
        features.append(
            {
                "type": "Feature",
                "geometry": {"type": "LineString", "coordinates": _lonlat_ring(path, home)},
                "properties": {"kind": "survey_path", "frames": len(frames)},
            }
        )
    return {"type": "FeatureCollection", "features": features}


CSV_FIELDS = (
    "date",
    "time",
    "latitude",
    "longitude",
    "stage",
    "density_class",
    "area_m2",
    "density_per_m2",
    "band_size_class",
    "confidence",
    "patch_id",
    "frames",
)


def csv_text(patches: Sequence[Patch], home: Home = DEFAULT_HOME) -> str:
    """eLocust3-style records, one per infested area (the CNN cannot tell stages apart)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CSV_FIELDS, lineterminator="\n")
    writer.writeheader()
    for patch in patches:
        n, e = patch.centroid_ne_m
        lat, lon, _ = ned_to_geodetic(np.array([n, e, 0.0]), home)
        props = patch_properties(patch)
        writer.writerow(
            {
                "date": props["date"],
                "time": props["time"],
                "latitude": f"{lat:.7f}",
                "longitude": f"{lon:.7f}",
                "stage": "unknown",
                "density_class": props["density_class"],
                "area_m2": f"{patch.area_m2:.1f}",
                "density_per_m2": f"{patch.density_per_m2:.1f}",
                "band_size_class": props["band_size_class"],
                "confidence": f"{patch.confidence:.3f}",
                "patch_id": patch.patch_id,
                "frames": " ".join(str(f) for f in patch.frames),
            }
        )
    return buf.getvalue()


def kml_text(
    frames: Sequence[FrameResult], patches: Sequence[Patch], home: Home = DEFAULT_HOME
) -> str:
    def coords(ring: list[list[float]]) -> str:
        return " ".join(f"{lon},{lat},0" for lon, lat in ring)

    parts = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        '<kml xmlns="http://www.opengis.net/kml/2.2"><Document>',
        "<name>Locust detections</name>",
        '<Style id="area"><LineStyle><color>ff0000ff</color><width>2</width></LineStyle>'
        "<PolyStyle><color>660000ff</color></PolyStyle></Style>",
        "<Folder><name>Infested areas</name>",
    ]
    for patch in patches:
        props = patch_properties(patch)
        rings = _polygon_lonlat(patch.polygon_ne_m, home)
        inner = "".join(
            f"<innerBoundaryIs><LinearRing><coordinates>{coords(r)}</coordinates>"
            "</LinearRing></innerBoundaryIs>"
            for r in rings[1:]
        )
        data = "".join(
            f'<Data name="{escape(k)}"><value>{escape(str(v))}</value></Data>'
            for k, v in props.items()
        )
        parts.append(
            f"<Placemark><name>patch {patch.patch_id}</name><styleUrl>#area</styleUrl>"
            f"<ExtendedData>{data}</ExtendedData><Polygon><outerBoundaryIs><LinearRing>"
            f"<coordinates>{coords(rings[0])}</coordinates></LinearRing></outerBoundaryIs>"
            f"{inner}</Polygon></Placemark>"
        )
    parts.append("</Folder><Folder><name>Detections</name>")
    for frame in frames:
        for d in frame.detections:
            parts.append(
                f"<Placemark><name>{d.confidence:.2f}</name><description>frame {d.image_index}"
                f" {escape(d.file)}</description><Point><coordinates>{d.lon_deg:.7f},"
                f"{d.lat_deg:.7f},0</coordinates></Point></Placemark>"
            )
    parts.append("</Folder>")
    if frames:
        path = _lonlat_ring(
            [(float(f.pose.position_ned_m[0]), float(f.pose.position_ned_m[1])) for f in frames],
            home,
        )
        parts.append(
            f"<Placemark><name>survey path</name><LineString><coordinates>"
            f"{coords(path)}</coordinates></LineString></Placemark>"
        )
    parts.append("</Document></kml>")
    return "\n".join(parts) + "\n"


def plot_map(
    frames: Sequence[FrameResult],
    patches: Sequence[Patch],
    path: Path,
    truth_polygons_ne_m: Sequence[np.ndarray] = (),
) -> None:
    """Survey path, frame footprints, detections and infested areas (east right, north up)."""
    fig = Figure(figsize=(8, 8), dpi=110)
    ax = fig.add_subplot()
    for frame in frames:
        fp = np.array(frame.footprint_ne_m + frame.footprint_ne_m[:1])
        ax.plot(fp[:, 1], fp[:, 0], color="0.8", lw=0.5)
    if frames:
        track = np.array([f.pose.position_ned_m[:2] for f in frames])
        ax.plot(track[:, 1], track[:, 0], "-", color="tab:blue", lw=1.2, label="survey path")
        ax.plot(track[:, 1], track[:, 0], ".", color="tab:blue", ms=3)
    for k, poly in enumerate(truth_polygons_ne_m):
        ring = np.vstack([poly, poly[:1]])
        ax.plot(
            ring[:, 1],
            ring[:, 0],
            "--",
            color="tab:green",
            lw=1.2,
            label="true patch" if k == 0 else None,
        )
    for k, patch in enumerate(patches):
        geoms = getattr(patch.polygon_ne_m, "geoms", [patch.polygon_ne_m])
        for g in geoms:
            xy = np.array(g.exterior.coords)
            ax.fill(
                xy[:, 1],
                xy[:, 0],
                color="tab:red",
                alpha=0.35,
                label="detected area" if k == 0 else None,
            )
    pts = np.array([(*d.ground_ne_m, d.confidence) for f in frames for d in f.detections])
    if len(pts):
        sc = ax.scatter(
            pts[:, 1], pts[:, 0], c=pts[:, 2], s=6, cmap="inferno", vmin=0.5, vmax=1.0, zorder=3
        )
        fig.colorbar(sc, ax=ax, shrink=0.7, label="locust probability")
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"Locust detections: {len(frames)} frames, {len(patches)} infested areas")
    ax.grid(True, alpha=0.3)
    if frames or patches:
        ax.legend(loc="upper right", fontsize=8)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    write_atomically(path, buf.getvalue())


def write_products(
    out_dir: str | os.PathLike[str],
    frames: Sequence[FrameResult],
    patches: Sequence[Patch],
    home: Home = DEFAULT_HOME,
    truth_polygons_ne_m: Sequence[np.ndarray] = (),
    make_map: bool = True,
) -> dict[str, Path]:
    """Write GeoJSON, CSV, KML (and the map PNG); each file is replaced atomically."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"geojson": out / GEOJSON_NAME, "csv": out / CSV_NAME, "kml": out / KML_NAME}
    write_atomically(paths["geojson"], json.dumps(geojson_document(frames, patches, home)) + "\n")
    write_atomically(paths["csv"], csv_text(patches, home))
    write_atomically(paths["kml"], kml_text(frames, patches, home))
    if make_map:
        paths["map"] = out / MAP_NAME
        plot_map(frames, patches, paths["map"], truth_polygons_ne_m)
    return paths
