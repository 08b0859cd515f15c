"""The survey camera: QGC's footprint maths and the pinhole projection it implies.

Survey maths follow QGroundControl's ``CameraCalc::_recalcTriggerDistance``:
``GSD = distance · sensor_width / (image_width · focal_length)``, footprint across track =
``image_width · GSD``, along track = ``image_height · GSD`` (landscape mount).

The projection is OpenCV's pinhole ``s [u, v, 1]ᵀ = K [R | t] X`` with pixel centres at
integer coordinates, ``u`` to the right and ``v`` down. The camera frame is x right,
y down, z along the optical axis. The default mount looks straight down with the top of
the image toward the nose, so x_cam → +y_body, y_cam → −x_body, z_cam → +z_body (FRD).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flightstack.frames import quat_to_dcm

#: Columns are the camera axes in the body frame (FRD) for the nadir mount.
R_NADIR_CAM_TO_FRD = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


class CameraError(ValueError):
    """An unknown camera preset or impossible camera figures."""


@dataclass(frozen=True)
class Camera:
    """A frame camera, described the way QGC's camera list describes one."""

    name: str
    sensor_width_mm: float
    sensor_height_mm: float
    focal_length_mm: float
    image_width_px: int
    image_height_px: int

    def __post_init__(self) -> None:
        for field_name in ("sensor_width_mm", "sensor_height_mm", "focal_length_mm"):
            value = getattr(self, field_name)
            if not (np.isfinite(value) and value > 0.0):
                raise CameraError(f"camera {self.name!r}: {field_name} must be > 0, got {value}")
        for field_name in ("image_width_px", "image_height_px"):
            value = getattr(self, field_name)
            if not (isinstance(value, int) and value > 0):
                raise CameraError(
                    f"camera {self.name!r}: {field_name} must be a positive integer, got {value}"
                )

    def gsd_m(self, distance_m: float) -> float:
        """Ground sampling distance (m per pixel) at ``distance_m`` from flat ground."""
        return distance_m * self.sensor_width_mm / (self.image_width_px * self.focal_length_mm)

    def distance_for_gsd_m(self, gsd_m: float) -> float:
        """Distance to the ground (m) at which one pixel covers ``gsd_m``."""
        return gsd_m * self.image_width_px * self.focal_length_mm / self.sensor_width_mm

    def footprint_m(self, distance_m: float) -> tuple[float, float]:
        """Ground footprint ``(across_track_m, along_track_m)`` of one nadir frame."""
        gsd = self.gsd_m(distance_m)
        return self.image_width_px * gsd, self.image_height_px * gsd

    @property
    def intrinsics(self) -> np.ndarray:
        """The 3×3 camera matrix K (pixels)."""
        fx = self.focal_length_mm * self.image_width_px / self.sensor_width_mm
        fy = self.focal_length_mm * self.image_height_px / self.sensor_height_mm
        cx = (self.image_width_px - 1) / 2.0
        cy = (self.image_height_px - 1) / 2.0
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


#: Presets: QGC's figures for real cameras, plus the SITL's own survey camera.
CAMERAS: dict[str, Camera] = {
    camera.name.lower(): camera
    for camera in (
        Camera("Sony ILCE-QX1", 23.2, 15.4, 16.0, 5456, 3632),
        Camera("Typhoon H CGO3+", 6.264, 4.698, 14.0, 4000, 3000),
        # A 1/2.3" sensor behind an 8 mm lens at 2048×1536: 1.13 cm/px from 30 m, so an
        # adult locust (6–9 cm) spans 5–8 pixels.
        Camera("SITL survey 2K", 6.17, 4.63, 8.0, 2048, 1536),
    )
}
DEFAULT_CAMERA = CAMERAS["sitl survey 2k"]


def camera_by_name(name: str) -> Camera:
    """The preset called ``name`` (case-insensitive); ``CameraError`` lists the known ones."""
    try:
        return CAMERAS[name.strip().lower()]
    except KeyError:
        known = ", ".join(repr(c.name) for c in CAMERAS.values())
        raise CameraError(f"unknown camera {name!r}; known cameras: {known}") from None


def pixel_rays_ned(
    camera: Camera,
    q_frd_to_ned: np.ndarray,
    pixels_uv: np.ndarray,
    r_cam_to_frd: np.ndarray = R_NADIR_CAM_TO_FRD,
) -> np.ndarray:
    """Unit rays (N, 3) in NED through the pixels ``pixels_uv`` (N, 2)."""
    uv1 = np.column_stack([np.asarray(pixels_uv, dtype=float), np.ones(len(pixels_uv))])
    rays_cam = uv1 @ np.linalg.inv(camera.intrinsics).T
    rays_ned = rays_cam @ (quat_to_dcm(np.asarray(q_frd_to_ned, dtype=float)) @ r_cam_to_frd).T
    return rays_ned / np.linalg.norm(rays_ned, axis=1, keepdims=True)


def ground_points_ned(
    camera: Camera,
    position_ned_m: np.ndarray,
    q_frd_to_ned: np.ndarray,
    pixels_uv: np.ndarray,
    ground_down_m: float = 0.0,
    r_cam_to_frd: np.ndarray = R_NADIR_CAM_TO_FRD,
) -> np.ndarray:
    """Where the rays through ``pixels_uv`` meet the flat ground ``D = ground_down_m``.

    Returns (N, 3) NED points; rows are NaN for rays that never reach the ground.
    """
    rays = pixel_rays_ned(camera, q_frd_to_ned, pixels_uv, r_cam_to_frd)
    height_m = ground_down_m - float(position_ned_m[2])
    with np.errstate(divide="ignore", invalid="ignore"):
        t = height_m / rays[:, 2]
    t = np.where((rays[:, 2] > 1e-9) & (height_m > 0.0), t, np.nan)
    return np.asarray(position_ned_m, dtype=float) + t[:, None] * rays


def project_ned(
    camera: Camera,
    position_ned_m: np.ndarray,
    q_frd_to_ned: np.ndarray,
    points_ned_m: np.ndarray,
    r_cam_to_frd: np.ndarray = R_NADIR_CAM_TO_FRD,
) -> np.ndarray:
    """Pixels (N, 2) where the NED points (N, 3) appear; NaN for points behind the camera."""
    r_ned_to_cam = (quat_to_dcm(np.asarray(q_frd_to_ned, dtype=float)) @ r_cam_to_frd).T
    points_cam = (np.asarray(points_ned_m, dtype=float) - position_ned_m) @ r_ned_to_cam.T
    uvw = points_cam @ camera.intrinsics.T
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = uvw[:, :2] / uvw[:, 2:3]
    uv[points_cam[:, 2] <= 1e-9] = np.nan
    return uv
