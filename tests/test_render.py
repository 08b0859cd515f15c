"""The camera renderer and the tile generator: camera maths, coherence, determinism."""

import math

import cv2
import numpy as np
import pytest

from flightstack.camera import DEFAULT_CAMERA, Camera
from flightstack.frames import quat_from_euler
from sitl.world import (
    MIN_VISIBLE_LENGTH_PX,
    PatchSpec,
    RenderError,
    WorldError,
    frame_geometry,
    generate_world,
    render_frame,
    render_tiles,
)
from sitl.world.render import insect_capsules

AREA = np.array([[-60.0, -60.0], [-60.0, 60.0], [60.0, 60.0], [60.0, -60.0]])
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])
SQUARE = np.array([[-8.0, -10.0], [-8.0, 10.0], [8.0, 10.0], [8.0, -10.0]])


@pytest.fixture(scope="module")
def sparse_world():
    """Solitary adults, sparse enough that no two bodies touch in a frame."""
    spec = PatchSpec("adult", "gregarious", 0.25, polygon_ne_m=SQUARE, maturity="mature")
    return generate_world(5, AREA, patches=[spec])


def test_an_adult_spans_the_pixels_the_camera_maths_gives(sparse_world):
    gsd = DEFAULT_CAMERA.gsd_m(30.0)
    assert 0.08 / gsd == pytest.approx(7.08, abs=0.02)
    geo = frame_geometry(DEFAULT_CAMERA, np.array([0.0, 0.0, -30.0]), LEVEL)
    bodies, _ = insect_capsules(sparse_world, geo)
    u0, v0, s = geo.project(bodies.n0, bodies.e0)
    u1, v1, _ = geo.project(bodies.n1, bodies.e1)
    length_px = np.hypot(u1 - u0, v1 - v0) + 2 * bodies.radius_m * s
    n = sparse_world.insects_in(*geo.bounds_ne_m)
    assert np.allclose(length_px, n.length_m / gsd, rtol=2e-3)


def test_rendered_insects_match_the_world(sparse_world):
    pos = np.array([0.0, 0.0, -30.0])
    with_bugs = render_frame(sparse_world, DEFAULT_CAMERA, pos, LEVEL).astype(int)
    without = render_frame(sparse_world, DEFAULT_CAMERA, pos, LEVEL, draw_insects=False)
    diff = np.abs(with_bugs - without).max(axis=2)
    _, _, stats, _ = cv2.connectedComponentsWithStats((diff > 25).astype(np.uint8), 8)
    blobs = stats[1:]
    geo = frame_geometry(DEFAULT_CAMERA, pos, LEVEL)
    expected = sparse_world.insects_in(*geo.bounds_ne_m, margin_m=0.0)
    # 16 m × 20 m at 0.25 /m² is about 80 insects, all in the 23 m × 17 m frame's view.
    assert abs(len(blobs) - len(expected)) <= max(2, 0.05 * len(expected))
    extent = np.hypot(blobs[:, cv2.CC_STAT_WIDTH], blobs[:, cv2.CC_STAT_HEIGHT])
    assert np.median(extent) == pytest.approx(np.median(expected.length_m) / 0.0113, abs=1.5)


def test_overlapping_frames_see_the_same_ground():
    world = generate_world(8, AREA)
    cam = DEFAULT_CAMERA
    # North maps to image rows, so the ground per row is set by fy (pixels are not square).
    row_m = 30.0 / cam.intrinsics[1, 1]
    window = (600, 400, 400, 300)
    a = render_frame(world, cam, np.array([0.0, 0.0, -30.0]), LEVEL, window=window)
    # Moved north by exactly 200 pixels of ground: the same ground is 200 rows lower.
    b = render_frame(world, cam, np.array([200 * row_m, 0.0, -30.0]), LEVEL,
                     window=(600, 600, 400, 300))  # fmt: skip
    assert np.abs(a.astype(int) - b.astype(int)).mean() < 0.05
    # A different pose (tilted, yawed, lower) resampled into the first frame's pixels.
    q = quat_from_euler(0.05, -0.04, 0.7)
    pos = np.array([1.0, -0.5, -26.0])
    c = render_frame(world, cam, pos, q)
    geo_a = frame_geometry(cam, np.array([0.0, 0.0, -30.0]), LEVEL, window)
    geo_c = frame_geometry(cam, pos, q)
    vv, uu = np.mgrid[0:300, 0:400]
    pix = np.stack([uu.ravel() + 600, vv.ravel() + 400, np.ones(uu.size)])
    g = geo_a.h_img_to_ground @ pix
    uc, vc, _ = geo_c.project(g[0] / g[2], g[1] / g[2])
    warped = cv2.remap(c, uc.reshape(300, 400).astype(np.float32),
                       vc.reshape(300, 400).astype(np.float32), cv2.INTER_LINEAR)  # fmt: skip
    agree = np.abs(a.astype(int) - warped.astype(int)).mean()
    unrelated = np.abs(a.astype(int) - c[:300, :400].astype(int)).mean()
    assert agree < 6.0 and agree < 0.4 * unrelated


def test_a_seed_reproduces_frames_bit_for_bit():
    world = generate_world(8, AREA)
    pos = np.array([3.0, 4.0, -25.0])
    q = quat_from_euler(0.02, 0.01, 1.0)
    cam = Camera("test 640", 6.17, 4.63, 8.0, 640, 480)
    a = render_frame(world, cam, pos, q, np.random.default_rng(3))
    b = render_frame(generate_world(8, AREA), cam, pos, q, np.random.default_rng(3))
    c = render_frame(world, cam, pos, q, np.random.default_rng(4))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert a.dtype == np.uint8 and a.shape == (480, 640, 3)


def test_impossible_poses_are_refused():
    world = generate_world(8, AREA)
    with pytest.raises(RenderError, match="above the ground"):
        render_frame(world, DEFAULT_CAMERA, np.array([0.0, 0.0, 1.0]), LEVEL)
    with pytest.raises(RenderError, match="horizon"):
        render_frame(world, DEFAULT_CAMERA, np.array([0.0, 0.0, -30.0]),
                     quat_from_euler(1.4, 0.0, 0.0))  # fmt: skip
    with pytest.raises(RenderError, match="unit quaternion"):
        render_frame(world, DEFAULT_CAMERA, np.array([0.0, 0.0, -30.0]), 2 * LEVEL)


@pytest.fixture(scope="module")
def tiles():
    return render_tiles(21, 96, tile_px=64)


def test_tiles_follow_the_label_rule(tiles):
    assert tiles.images.shape == (96, 64, 64, 3) and tiles.images.dtype == np.uint8
    assert set(np.unique(tiles.labels)) == {0, 1}
    assert 0.3 < tiles.labels.mean() < 0.7
    pos = tiles.labels == 1
    assert (tiles.insects[pos] >= 1).all() and (tiles.insects[~pos] == 0).all()
    assert set(tiles.stage[pos]) <= {"hopper", "adult"} and set(tiles.stage[~pos]) == {""}
    assert set(tiles.phase[pos]) == {"solitary", "gregarious"}
    assert (tiles.altitude_m >= 20.0).all() and (tiles.altitude_m <= 40.0).all()
    assert np.all(tiles.tilt_rad <= math.radians(8.0) + 1e-12)
    kinds = set(tiles.negative_kind[~pos])
    assert "desert" in kinds and len(kinds - {"desert"}) >= 2  # hard negatives present
    assert MIN_VISIBLE_LENGTH_PX >= 1.5  # a 3rd-instar hopper at 30 m; 1st instars never


def test_tile_seeds_are_disjoint_and_reproducible(tiles):
    again = render_tiles(21, 96, tile_px=64)
    assert np.array_equal(again.images, tiles.images)
    assert np.array_equal(again.labels, tiles.labels)
    other = render_tiles(22, 32, tile_px=64)
    assert not set(other.world_seed) & set(tiles.world_seed)


def test_tiles_aimed_at_solitarious_patches(tiles):
    aimed = render_tiles(21, 48, tile_px=64, aim_phase="solitary")
    pos = aimed.labels == 1
    assert pos.any() and (~pos).any()
    assert set(aimed.phase[pos]) == {"solitary"} and set(aimed.phase[~pos]) == {""}
    assert (aimed.insects[~pos] == 0).all() and "desert" in set(aimed.negative_kind[~pos])
    assert aimed.meta["aim_phase"] == "solitary" and "aim_phase" not in tiles.meta
    # Their own stream of worlds: no world shared with the same seed's ordinary set.
    assert not set(aimed.world_seed) & set(tiles.world_seed)
    again = render_tiles(21, 48, tile_px=64, aim_phase="solitary")
    assert np.array_equal(again.images, aimed.images)
    only = render_tiles(23, 16, tile_px=64, positive_fraction=1.0, aim_phase="solitary")
    assert (only.labels == 1).all() and set(only.phase) == {"solitary"}
    for bad in ("solitarious", "", "SOLITARY"):
        with pytest.raises(WorldError, match="aim_phase"):
            render_tiles(21, 4, tile_px=64, aim_phase=bad)


def test_tile_sets_save_and_load(tiles, tmp_path):
    path = tmp_path / "tiles.npz"
    tiles.save(path)
    back = type(tiles).load(path)
    assert np.array_equal(back.images, tiles.images)
    assert np.array_equal(back.stage, tiles.stage)
