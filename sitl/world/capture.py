"""Camera captures on disk: JPEGs with EXIF GPS tags and the ``captures.jsonl`` records.

EXIF GPS tags per the Exif 2.3 GPS IFD (CIPA DC-008; ExifTool's GPS tag table):
GPSLatitudeRef/GPSLatitude (N/S, degrees-minutes-seconds rationals), GPSLongitudeRef/
GPSLongitude, GPSAltitudeRef (0 = above sea level)/GPSAltitude, GPSTimeStamp/GPSDateStamp
(UTC), GPSMapDatum "WGS-84". One record per frame, one JSON object a line, appended only
after the JPEG is complete under its final name (written to a temporary name, flushed,
renamed), so a record never points at a missing or half-written file.
"""

from __future__ import annotations

import datetime as dt
import io
import json
import math
from dataclasses import asdict, dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import piexif

from flightstack.camera import Camera
from flightstack.files import append_line_durably, write_atomically
from sitl.world.errors import CaptureError

CAPTURES_FILE = "captures.jsonl"
JPEG_QUALITY = 92
#: Full-resolution colour (4:4:4, no chroma subsampling), as survey cameras' finest JPEG
#: modes: a 3 cm hopper is 3 px long at 30 m, and 4:2:0 would blur its black-and-yellow
#: pattern into the sand (patch recall of a 25 /m² band, offline: 55 positive tiles at
#: 4:4:4, 3 at 4:2:0).
JPEG_PARAMS = [
    cv2.IMWRITE_JPEG_QUALITY,
    JPEG_QUALITY,
    cv2.IMWRITE_JPEG_SAMPLING_FACTOR,
    cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444,
]


@dataclass(frozen=True)
class CaptureRecord:
    """One frame: the vehicle's estimated pose at capture (what a camera logs) and the truth.

    ``position_ned_m``/``q_frd_to_ned`` are the estimate; ``truth_*`` the simulator's pose
    the frame was rendered from. ``camera`` holds the ``Camera`` fields (see
    ``camera_model``).
    """

    image_index: int
    time_usec: int
    file_name: str
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    relative_alt_m: float
    position_ned_m: tuple[float, float, float]
    q_frd_to_ned: tuple[float, float, float, float]
    truth_position_ned_m: tuple[float, float, float]
    truth_q_frd_to_ned: tuple[float, float, float, float]
    camera: dict[str, Any]
    time_utc_usec: int = 0
    home: dict[str, float] | None = None

    def camera_model(self) -> Camera:
        """The camera (intrinsics via ``Camera.intrinsics``) that took the frame."""
        try:
            return Camera(**self.camera)
        except (TypeError, ValueError) as exc:
            raise CaptureError(f"image {self.image_index}: bad camera {self.camera!r}") from exc

    def to_json(self) -> str:
        return json.dumps(asdict(self), separators=(",", ":"))

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CaptureRecord:
        return cls(
            image_index=int(d["image_index"]),
            time_usec=int(d["time_usec"]),
            file_name=str(d["file_name"]),
            lat_deg=float(d["lat_deg"]),
            lon_deg=float(d["lon_deg"]),
            alt_msl_m=float(d["alt_msl_m"]),
            relative_alt_m=float(d["relative_alt_m"]),
            position_ned_m=_tuple(d["position_ned_m"], 3),
            q_frd_to_ned=_tuple(d["q_frd_to_ned"], 4),
            truth_position_ned_m=_tuple(d["truth_position_ned_m"], 3),
            truth_q_frd_to_ned=_tuple(d["truth_q_frd_to_ned"], 4),
            camera=dict(d["camera"]),
            time_utc_usec=int(d.get("time_utc_usec", 0)),
            home=d.get("home"),
        )


def _tuple(value: Any, size: int) -> Any:
    out = tuple(float(x) for x in value)
    if len(out) != size:
        raise ValueError(f"expected {size} numbers, got {len(out)}")
    return out


def camera_dict(camera: Camera) -> dict[str, Any]:
    return {
        "name": camera.name,
        "sensor_width_mm": camera.sensor_width_mm,
        "sensor_height_mm": camera.sensor_height_mm,
        "focal_length_mm": camera.focal_length_mm,
        "image_width_px": camera.image_width_px,
        "image_height_px": camera.image_height_px,
    }


def _dms(value_deg: float) -> tuple[tuple[int, int], tuple[int, int], tuple[int, int]]:
    value = abs(value_deg)
    d = int(value)
    m = int((value - d) * 60)
    s = (value - d - m / 60) * 3600
    # Seconds to 1/10000 s (about 3 mm): far below GNSS error.
    return (d, 1), (m, 1), (round(s * 10000), 10000)


def exif_bytes(record: CaptureRecord) -> bytes:
    """The EXIF block (0th, Exif and GPS IFDs) for a capture."""
    when = dt.datetime.fromtimestamp(record.time_utc_usec / 1e6, tz=dt.UTC)
    alt = Fraction(abs(record.alt_msl_m)).limit_denominator(1000)
    gps = {
        piexif.GPSIFD.GPSVersionID: (2, 3, 0, 0),
        piexif.GPSIFD.GPSLatitudeRef: b"N" if record.lat_deg >= 0 else b"S",
        piexif.GPSIFD.GPSLatitude: _dms(record.lat_deg),
        piexif.GPSIFD.GPSLongitudeRef: b"E" if record.lon_deg >= 0 else b"W",
        piexif.GPSIFD.GPSLongitude: _dms(record.lon_deg),
        piexif.GPSIFD.GPSAltitudeRef: 0 if record.alt_msl_m >= 0 else 1,
        piexif.GPSIFD.GPSAltitude: (alt.numerator, alt.denominator),
        piexif.GPSIFD.GPSTimeStamp: (
            (when.hour, 1),
            (when.minute, 1),
            (when.second * 1000 + when.microsecond // 1000, 1000),
        ),
        piexif.GPSIFD.GPSDateStamp: when.strftime("%Y:%m:%d").encode(),
        piexif.GPSIFD.GPSMapDatum: b"WGS-84",
    }
    stamp = when.strftime("%Y:%m:%d %H:%M:%S").encode()
    cam = record.camera
    zeroth = {
        piexif.ImageIFD.Make: b"locust-flightstack SITL",
        piexif.ImageIFD.Model: str(cam.get("name", "")).encode(),
        piexif.ImageIFD.DateTime: stamp,
        piexif.ImageIFD.ImageDescription: f"image {record.image_index}".encode(),
    }
    focal = Fraction(float(cam.get("focal_length_mm", 0.0))).limit_denominator(1000)
    exif = {
        piexif.ExifIFD.DateTimeOriginal: stamp,
        piexif.ExifIFD.SubSecTimeOriginal: f"{when.microsecond // 1000:03d}".encode(),
        piexif.ExifIFD.FocalLength: (focal.numerator, focal.denominator),
        piexif.ExifIFD.PixelXDimension: int(cam.get("image_width_px", 0)),
        piexif.ExifIFD.PixelYDimension: int(cam.get("image_height_px", 0)),
    }
    return piexif.dump({"0th": zeroth, "Exif": exif, "GPS": gps, "1st": {}, "thumbnail": None})


def read_exif_gps(path: str | Path) -> tuple[float, float, float]:
    """``(lat_deg, lon_deg, alt_msl_m)`` from a JPEG's EXIF GPS tags."""
    try:
        gps = piexif.load(str(path))["GPS"]

        def deg(tag: int, ref_tag: int, negative: bytes) -> float:
            (d, m, s) = (a / b for a, b in gps[tag])
            sign = -1.0 if gps[ref_tag] == negative else 1.0
            return sign * (d + m / 60 + s / 3600)

        lat = deg(piexif.GPSIFD.GPSLatitude, piexif.GPSIFD.GPSLatitudeRef, b"S")
        lon = deg(piexif.GPSIFD.GPSLongitude, piexif.GPSIFD.GPSLongitudeRef, b"W")
        a, b = gps[piexif.GPSIFD.GPSAltitude]
        alt = (a / b) * (-1.0 if gps.get(piexif.GPSIFD.GPSAltitudeRef, 0) == 1 else 1.0)
    except (OSError, KeyError, ValueError, TypeError, ZeroDivisionError) as exc:
        raise CaptureError(f"{path}: no readable EXIF GPS position ({exc})") from exc
    return lat, lon, alt


def write_capture(frames_dir: str | Path, record: CaptureRecord, image_rgb: np.ndarray) -> Path:
    """Write the JPEG (with EXIF) under ``record.file_name``, then append the record."""
    frames_dir = Path(frames_dir)
    if image_rgb.dtype != np.uint8 or image_rgb.ndim != 3 or image_rgb.shape[2] != 3:
        raise CaptureError(
            f"image {record.image_index}: expected (H, W, 3) uint8 RGB, got "
            f"{image_rgb.shape} {image_rgb.dtype}"
        )
    ok, jpeg = cv2.imencode(".jpg", image_rgb[:, :, ::-1], JPEG_PARAMS)
    if not ok:
        raise CaptureError(f"image {record.image_index}: JPEG encoding failed")
    out = io.BytesIO()
    piexif.insert(exif_bytes(record), jpeg.tobytes(), out)
    final = frames_dir / record.file_name
    try:
        frames_dir.mkdir(parents=True, exist_ok=True)
        write_atomically(final, out.getvalue())
        with open(frames_dir / CAPTURES_FILE, "a", encoding="utf-8") as f:
            append_line_durably(f, record.to_json())
    except OSError as exc:
        raise CaptureError(f"{final}: cannot write the capture ({exc})") from exc
    return final


def read_captures(frames_dir: str | Path) -> list[CaptureRecord]:
    """The records of ``frames_dir/captures.jsonl`` in order.

    A truncated last line (a crash mid-write) is skipped; any other bad line raises
    ``CaptureError`` naming the file and line.
    """
    path = Path(frames_dir) / CAPTURES_FILE
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CaptureError(f"{path}: cannot read the capture records ({exc})") from exc
    lines = text.split("\n")
    complete = text.endswith("\n")
    records = []
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        last = number == len(lines) or (number == len(lines) - 1 and complete)
        try:
            records.append(CaptureRecord.from_dict(json.loads(line)))
        except (ValueError, KeyError, TypeError) as exc:
            if last and not complete:
                break  # the partial line a crash left behind
            raise CaptureError(f"{path}:{number}: bad capture record ({exc})") from exc
    return records


def frame_file_name(image_index: int) -> str:
    return f"frame_{image_index:05d}.jpg"


def finite_or_raise(name: str, values: np.ndarray) -> None:
    if not np.all(np.isfinite(values)):
        raise CaptureError(f"{name} must be finite, got {values}")


def utc_usec(epoch_utc: dt.datetime, time_s: float) -> int:
    """Microseconds since the Unix epoch of ``epoch_utc + time_s``."""
    return int(round(epoch_utc.timestamp() * 1e6)) + int(math.floor(time_s * 1e6 + 0.5))
