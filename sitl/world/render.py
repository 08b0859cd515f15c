"""A camera frame of the world from a pose: perspective ground, objects, insects, optics.

Each pixel's ray meets the flat ground (D = 0) through the ground-to-image homography
``H = K [r1 r2 t]`` of the pinhole model (Hartley and Zisserman, *Multiple View Geometry*,
§8.1.1; OpenCV calib3d ``s[u, v, 1]ᵀ = K [R | t] X``), and the terrain is evaluated there.
Ground objects and insects are capsules in ground metres whose ends are projected with the
same homography, so their sizes in pixels follow the camera maths (an 8 cm adult at 30 m
through the SITL survey camera spans about 7 px). Then a lens blur (Gaussian, σ ≈ 0.6 px)
and, when an ``rng`` is given, exposure and white-balance variation, vignetting and sensor
noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from flightstack.camera import R_NADIR_CAM_TO_FRD, Camera
from flightstack.frames import quat_to_dcm
from sitl.world.errors import RenderError
from sitl.world.noise import hash_u64
from sitl.world.raster import Capsules, darken_capsules, draw_capsules
from sitl.world.terrain import RIPPLE_PROFILE, shade_ground
from sitl.world.world import World

#: Rays this close to the horizon (cosine of the angle from nadir) are refused.
MIN_RAY_DOWN = 0.15
#: Lens blur (pixels, Gaussian sigma).
LENS_BLUR_PX = 0.6
#: Shadow strength of an insect.
INSECT_SHADOW = 0.35


@dataclass(frozen=True)
class FrameGeometry:
    """Where a window of the camera image looks on the ground."""

    h_ground_to_img: np.ndarray  # (N, E, 1) -> full-image (u, v, w)
    h_img_to_ground: np.ndarray
    window: tuple[int, int, int, int]  # u0, v0, width, height
    footprint_ne_m: np.ndarray  # (4, 2) ground under the window's corners
    altitude_m: float

    @property
    def bounds_ne_m(self) -> tuple[float, float, float, float]:
        lo = self.footprint_ne_m.min(axis=0)
        hi = self.footprint_ne_m.max(axis=0)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    def project(
        self, n_m: np.ndarray, e_m: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Window pixel coordinates and local scale (px per m) of ground points."""
        h = self.h_ground_to_img
        w = h[2, 0] * n_m + h[2, 1] * e_m + h[2, 2]
        u = (h[0, 0] * n_m + h[0, 1] * e_m + h[0, 2]) / w - self.window[0]
        v = (h[1, 0] * n_m + h[1, 1] * e_m + h[1, 2]) / w - self.window[1]
        # Local scale: the square root of the Jacobian's determinant, det(H) / w³.
        scale = np.sqrt(np.abs(np.linalg.det(h)) / np.abs(w) ** 3)
        return u, v, scale


def frame_geometry(
    camera: Camera,
    position_ned_m: np.ndarray,
    q_frd_to_ned: np.ndarray,
    window: tuple[int, int, int, int] | None = None,
    r_cam_to_frd: np.ndarray = R_NADIR_CAM_TO_FRD,
) -> FrameGeometry:
    """The homographies and ground footprint of a pose; ``RenderError`` if unusable."""
    pos = np.asarray(position_ned_m, dtype=float).reshape(3)
    q = np.asarray(q_frd_to_ned, dtype=float).reshape(4)
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(q))):
        raise RenderError(f"pose must be finite, got position {pos} and attitude {q}")
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > 1e-3:
        raise RenderError(f"q_frd_to_ned must be a unit quaternion, got norm {norm:.6f}")
    altitude = -float(pos[2])
    if altitude <= 0.05:
        raise RenderError(f"camera must be above the ground (D < 0), got D = {pos[2]:.3f} m")
    if window is None:
        window = (0, 0, camera.image_width_px, camera.image_height_px)
    u0, v0, w, h = (int(x) for x in window)
    if w <= 0 or h <= 0:
        raise RenderError(f"render window must have a positive size, got {window}")
    r_cam_to_ned = quat_to_dcm(q / norm) @ r_cam_to_frd
    r_ned_to_cam = r_cam_to_ned.T
    k = camera.intrinsics
    h_g2i = k @ np.column_stack([r_ned_to_cam[:, 0], r_ned_to_cam[:, 1], -r_ned_to_cam @ pos])
    h_i2g = np.linalg.inv(h_g2i)
    corners = np.array(
        [[u0 - 0.5, v0 - 0.5], [u0 + w - 0.5, v0 - 0.5], [u0 + w - 0.5, v0 + h - 0.5],
         [u0 - 0.5, v0 + h - 0.5]]
    )  # fmt: skip
    rays = np.column_stack([corners, np.ones(4)]) @ np.linalg.inv(k).T @ r_cam_to_ned.T
    down = rays[:, 2] / np.linalg.norm(rays, axis=1)
    if np.any(down < MIN_RAY_DOWN):
        worst_deg = math.degrees(math.acos(max(-1.0, float(down.min()))))
        raise RenderError(
            f"the camera sees too close to the horizon (ray {worst_deg:.0f}° from nadir)"
        )
    g = np.column_stack([corners, np.ones(4)]) @ h_i2g.T
    footprint = g[:, :2] / g[:, 2:3]
    return FrameGeometry(h_g2i, h_i2g, (u0, v0, w, h), footprint, altitude)


def _in_view(
    img: np.ndarray, geo: FrameGeometry, caps: Capsules
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The capsules' end points and radii in pixels, and the indices of those in the image."""
    u0, v0, s0 = geo.project(caps.n0, caps.e0)
    u1, v1, _ = geo.project(caps.n1, caps.e1)
    r = caps.radius_m * s0
    h, w = img.shape[:2]
    keep = (
        (np.maximum(u0, u1) + r > -1) & (np.minimum(u0, u1) - r < w)
        & (np.maximum(v0, v1) + r > -1) & (np.minimum(v0, v1) - r < h)
    )  # fmt: skip
    return u0, v0, u1, v1, r, np.nonzero(keep)[0]


def _draw(img: np.ndarray, geo: FrameGeometry, caps: Capsules, sun_px: np.ndarray) -> None:
    if len(caps) == 0:
        return
    u0, v0, u1, v1, r, idx = _in_view(img, geo, caps)
    if len(idx) == 0:
        return
    draw_capsules(
        img, u0[idx], v0[idx], u1[idx], v1[idx], r[idx], caps.color_a[idx], caps.color_b[idx],
        caps.stripes[idx], caps.alpha[idx], caps.shade[idx], float(sun_px[0]), float(sun_px[1]),
    )  # fmt: skip


def _darken(img: np.ndarray, geo: FrameGeometry, caps: Capsules, strength: np.ndarray) -> None:
    if len(caps) == 0:
        return
    u0, v0, u1, v1, r, idx = _in_view(img, geo, caps)
    if len(idx):
        darken_capsules(img, u0[idx], v0[idx], u1[idx], v1[idx], r[idx], strength[idx])


def insect_capsules(world: World, geo: FrameGeometry) -> tuple[Capsules, Capsules]:
    """Bodies and shadows (ground metres) of the insects that may show in the window."""
    n_min, e_min, n_max, e_max = geo.bounds_ne_m
    bugs = world.insects_in(n_min, e_min, n_max, e_max)
    bodies = bugs.capsules()
    off = world.terrain.params.shadow_offset_ne_m(bugs.height_m).reshape(len(bugs), 2)
    shadows = Capsules(
        bodies.n0 + off[:, 0], bodies.e0 + off[:, 1], bodies.n1 + off[:, 0],
        bodies.e1 + off[:, 1], bodies.radius_m,
    )  # fmt: skip
    return bodies, shadows


def render_frame(
    world: World,
    camera: Camera,
    position_ned_m: np.ndarray,
    q_frd_to_ned: np.ndarray,
    rng: np.random.Generator | None = None,
    *,
    window: tuple[int, int, int, int] | None = None,
    draw_insects: bool = True,
    r_cam_to_frd: np.ndarray = R_NADIR_CAM_TO_FRD,
) -> np.ndarray:
    """The (H, W, 3) uint8 RGB frame the camera takes at the pose.

    ``window = (u0, v0, width, height)`` renders only that part of the image (the tile
    generator's crops); ``rng`` adds exposure variation and noise (none without it).
    """
    geo = frame_geometry(camera, position_ned_m, q_frd_to_ned, window, r_cam_to_frd)
    u0, v0, w, h = geo.window
    n_min, e_min, n_max, e_max = geo.bounds_ne_m
    terrain = world.terrain
    coarse, ci0, cj0 = terrain.coarse_for(n_min, e_min, n_max, e_max)
    img: np.ndarray = np.empty((h, w, 3), dtype=np.uint8)
    shade_ground(img, geo.h_img_to_ground, float(u0), float(v0), coarse, ci0, cj0,
                 terrain.packed, terrain.params.seed, RIPPLE_PROFILE)  # fmt: skip

    # The sun's direction in the image, for the lit side of rocks and bodies.
    centre = geo.footprint_ne_m.mean(axis=0)
    sun = terrain.params.sun_ne
    pu, pv, _ = geo.project(np.array([centre[0], centre[0] + sun[0]]),
                            np.array([centre[1], centre[1] + sun[1]]))  # fmt: skip
    sun_px = np.array([pu[1] - pu[0], pv[1] - pv[0]])
    sun_px /= max(float(np.linalg.norm(sun_px)), 1e-9)

    objects = terrain.objects_in(n_min, e_min, n_max, e_max)
    _darken(img, geo, objects.shadows, objects.shadow_strength)
    _draw(img, geo, objects.bodies, sun_px)
    if draw_insects:
        bodies, shadows = insect_capsules(world, geo)
        _darken(img, geo, shadows, np.full(len(shadows), INSECT_SHADOW))
        _draw(img, geo, bodies, sun_px)

    img = cv2.GaussianBlur(img, (0, 0), LENS_BLUR_PX, borderType=cv2.BORDER_REPLICATE)
    if rng is not None:
        gain = rng.normal(1.0, 0.06) * rng.normal(1.0, 0.02, 3)
        noise_seed = int(rng.integers(0, 2**62))
        k = camera.intrinsics
        _expose(img, gain, 0.25, 2.5, noise_seed, float(u0), float(v0), float(k[0, 2]),
                float(k[1, 2]), float(k[0, 0]))  # fmt: skip
    return img


@njit(cache=True, nogil=True)
def _expose(
    img: np.ndarray, gain: np.ndarray, vignette: float, noise_dn: float, seed: int,
    u0: float, v0: float, cx: float, cy: float, f: float,
) -> None:  # fmt: skip
    """Exposure and white-balance gain, radial vignetting, sensor noise (σ = noise_dn)."""
    rows, cols = img.shape[0], img.shape[1]
    inv_f2 = 1.0 / (f * f)
    for r in range(rows):
        dv = v0 + r - cy
        for c in range(cols):
            du = u0 + c - cx
            fall = 1.0 - vignette * (du * du + dv * dv) * inv_f2
            bits = hash_u64(int(v0) + r, int(u0) + c, seed)
            for ch in range(3):
                # Two 10-bit uniforms per channel from one hash: a triangular distribution,
                # variance 1/6 of its unit range, scaled so that sigma = noise_dn.
                z1 = float((bits >> np.uint64(20 * ch)) & np.uint64(1023)) * (1.0 / 1024.0)
                z2 = float((bits >> np.uint64(20 * ch + 10)) & np.uint64(1023)) * (1.0 / 1024.0)
                v = img[r, c, ch] * gain[ch] * fall + (z1 + z2 - 1.0) * 2.449 * noise_dn
                img[r, c, ch] = np.uint8(min(max(v + 0.5, 0.0), 255.0))
