"""Camera maths: QGC's GSD formula and a pinhole projection that inverts itself."""

import numpy as np
import pytest

from flightstack.camera import (
    DEFAULT_CAMERA,
    CameraError,
    camera_by_name,
    ground_points_ned,
    project_ned,
)
from flightstack.frames import quat_from_euler


def test_gsd_matches_qgc_documented_example() -> None:
    # QGC's survey docs: Sony ILCE-QX1, 16 mm lens → 0.0266 cm/px per metre of altitude.
    qx1 = camera_by_name("sony ilce-qx1")
    assert qx1.gsd_m(100.0) * 100 == pytest.approx(2.66, abs=0.005)
    assert qx1.distance_for_gsd_m(qx1.gsd_m(42.0)) == pytest.approx(42.0)
    width_m, height_m = qx1.footprint_m(20.0)
    assert (width_m, height_m) == pytest.approx((29.0, 19.3), abs=0.05)


def test_nadir_frame_footprint_and_orientation() -> None:
    cam = DEFAULT_CAMERA
    w, h = cam.image_width_px - 1, cam.image_height_px - 1
    corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], dtype=float)
    pos = np.array([10.0, -5.0, -30.0])
    ground = ground_points_ned(cam, pos, quat_from_euler(0.0, 0.0, 0.0), corners)
    across, along = cam.footprint_m(30.0)
    # Image top is toward the nose (north at yaw 0), image right is east.
    assert ground[0, 0] - pos[0] == pytest.approx(along / 2, rel=1e-3)
    assert ground[1, 1] - pos[1] == pytest.approx(across / 2, rel=1e-3)
    assert np.allclose(ground[:, 2], 0.0)


def test_projection_round_trip_under_tilt_and_yaw() -> None:
    rng = np.random.default_rng(3)
    cam = DEFAULT_CAMERA
    q = quat_from_euler(0.08, -0.05, 1.2)
    pos = np.array([3.0, 4.0, -25.0])
    uv = rng.uniform([0, 0], [cam.image_width_px, cam.image_height_px], size=(50, 2))
    ground = ground_points_ned(cam, pos, q, uv)
    assert np.allclose(project_ned(cam, pos, q, ground), uv, atol=1e-6)


def test_points_behind_and_rays_into_the_sky_are_nan() -> None:
    cam = DEFAULT_CAMERA
    q_upside_down = quat_from_euler(np.pi, 0.0, 0.0)
    centre = np.array([[cam.image_width_px / 2, cam.image_height_px / 2]])
    assert np.isnan(ground_points_ned(cam, np.array([0, 0, -10.0]), q_upside_down, centre)).all()
    above_the_camera = np.array([[0.0, 0.0, -20.0]])
    behind = project_ned(cam, np.array([0, 0, -10.0]), quat_from_euler(0, 0, 0), above_the_camera)
    assert np.isnan(behind).all()


def test_unknown_camera_and_bad_figures_are_named() -> None:
    with pytest.raises(CameraError, match=r"unknown camera 'nikon'.*Sony ILCE-QX1"):
        camera_by_name("nikon")
    with pytest.raises(CameraError, match="focal_length_mm"):
        type(DEFAULT_CAMERA)("x", 6.0, 4.0, 0.0, 100, 100)
