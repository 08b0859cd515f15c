"""The survey world: seeded generation, patches, FAO classes, ground-truth GeoJSON."""

import json
import math

import numpy as np
import pytest
import shapely

from flightstack.geodetic import DEFAULT_HOME
from sitl.world import (
    PatchSpec,
    WorldError,
    fao_band_size_class,
    fao_density_class,
    fao_swarm_size_class,
    generate_world,
    read_ground_truth,
)

AREA = np.array([[0.0, 0.0], [0.0, 160.0], [120.0, 160.0], [120.0, 0.0]])


@pytest.fixture(scope="module")
def world():
    return generate_world(11, AREA)


def test_seed_reproduces_the_world_bit_for_bit(world):
    again = generate_world(11, AREA)
    assert len(again.insects) == len(world.insects)
    for name in ("n_m", "e_m", "heading_rad", "length_m", "color_a", "patch_id"):
        assert np.array_equal(getattr(again.insects, name), getattr(world.insects, name))
    assert [p.count for p in again.patches] == [p.count for p in world.patches]
    other = generate_world(12, AREA)
    assert len(other.insects) != len(world.insects) or not np.array_equal(
        other.insects.n_m, world.insects.n_m
    )


def test_patches_lie_in_the_area_apart_and_hold_their_insects(world):
    region = shapely.Polygon(AREA)
    shapes = [shapely.Polygon(p.polygon_ne_m) for p in world.patches]
    assert len(world.patches) >= 4
    assert {p.stage for p in world.patches} == {"hopper", "adult"}
    assert {p.phase for p in world.patches} == {"solitary", "gregarious"}
    for i, (patch, shape) in enumerate(zip(world.patches, shapes, strict=True)):
        assert region.contains(shape)
        assert patch.area_m2 == pytest.approx(shape.area)
        mine = world.insects.patch_id == patch.patch_id
        assert np.count_nonzero(mine) == patch.count
        assert patch.density_per_m2 == pytest.approx(patch.count / patch.area_m2)
        inside = shapely.contains_xy(shape, world.insects.n_m[mine], world.insects.e_m[mine])
        assert inside.all()
        for other in shapes[i + 1 :]:
            assert shape.distance(other) >= 3.0 - 1e-9


def test_insects_have_the_sizes_of_their_stage(world):
    for patch in world.patches:
        mine = world.insects.patch_id == patch.patch_id
        length = world.insects.length_m[mine]
        if patch.stage == "adult":
            assert length.min() >= 0.06 - 1e-12 and length.max() <= 0.09 + 1e-12
        else:
            assert length.max() <= 0.05 * 1.12 + 1e-12


def test_swarm_densities_follow_the_fao_figure():
    densities = []
    for seed in range(6):
        w = generate_world(seed, AREA, patch_mix={("adult", "gregarious"): 1.0}, patch_count=3)
        densities += [p.density_per_m2 for p in w.patches]
    assert all(15.0 <= d <= 160.0 for d in densities)
    assert 30.0 <= float(np.median(densities)) <= 80.0


def test_fao_classes():
    assert fao_density_class(0.001) == "isolated"  # 10 /ha
    assert fao_density_class(0.01) == "scattered"  # 100 /ha
    assert fao_density_class(50.0) == "group"
    assert fao_band_size_class(10.0) == "very small"
    assert fao_band_size_class(300.0) == "small"
    assert fao_band_size_class(5e4) == "medium"
    assert fao_swarm_size_class(5e5) == "very small"
    assert fao_swarm_size_class(5e6) == "small"


def test_explicit_patches_are_placed_as_given():
    poly = np.array([[10.0, 10.0], [10.0, 30.0], [25.0, 30.0], [25.0, 10.0]])
    w = generate_world(3, AREA, patches=[PatchSpec("adult", "gregarious", 50.0, polygon_ne_m=poly)])
    (patch,) = w.patches
    assert patch.area_m2 == pytest.approx(300.0)
    assert abs(patch.count - 15000) < 5 * math.sqrt(15000)
    assert patch.formation == "swarm" and patch.size_class == "very small"


def test_ground_truth_round_trips(world, tmp_path):
    path = tmp_path / "truth.geojson"
    world.write_ground_truth(path)
    doc = json.loads(path.read_text())
    assert doc["type"] == "FeatureCollection"
    ring = doc["features"][0]["geometry"]["coordinates"][0]
    assert ring[0] == ring[-1]
    lon, lat = ring[0]
    assert abs(lon - DEFAULT_HOME.lon_deg) < 0.01 and abs(lat - DEFAULT_HOME.lat_deg) < 0.01
    x, y = np.array(ring).T
    assert np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]) > 0  # RFC 7946: counter-clockwise
    back = read_ground_truth(path)
    assert len(back) == len(world.patches)
    for a, b in zip(world.patches, back, strict=True):
        assert np.abs(a.polygon_ne_m - b.polygon_ne_m).max() < 0.01
        assert np.abs(a.centroid_ne_m - b.centroid_ne_m).max() < 0.01
        assert (a.patch_id, a.stage, a.phase, a.count) == (b.patch_id, b.stage, b.phase, b.count)
        assert (a.density_class, a.formation, a.size_class) == (
            b.density_class,
            b.formation,
            b.size_class,
        )
        assert b.area_m2 == pytest.approx(a.area_m2, abs=1e-3)


def test_bad_input_is_named(tmp_path):
    with pytest.raises(WorldError, match="area_ne_m"):
        generate_world(1, np.array([[0.0, 0.0], [1.0, 1.0]]))
    with pytest.raises(WorldError, match="stage"):
        PatchSpec("larva", "solitary", 1.0, centre_ne_m=(0.0, 0.0), area_m2=5.0)
    with pytest.raises(WorldError, match="density"):
        PatchSpec("adult", "solitary", -1.0, centre_ne_m=(0.0, 0.0), area_m2=5.0)
    bad = tmp_path / "bad.geojson"
    bad.write_text("{not json")
    with pytest.raises(WorldError, match=r"bad\.geojson"):
        read_ground_truth(bad)


def test_positive_tiles_show_enough_visible_insects():
    from sitl.world.tiles import POSITIVE_MIN_INSECTS, render_tiles

    tiles = render_tiles(5, 40, tile_px=96, tiles_per_world=20)
    pos = tiles.labels == 1
    assert 0.3 < pos.mean() < 0.7  # dropped positives are redrawn as positives
    assert (tiles.insects[pos] >= POSITIVE_MIN_INSECTS).all()
    assert (tiles.insects[~pos] == 0).all()


def test_insect_maps_mark_the_insects_of_positive_tiles_only():
    from sitl.world.tiles import INSECT_MAP_CELL_PX, MAP_IGNORE, MAP_INSECT, render_tiles

    tiles = render_tiles(5, 40, tile_px=96, tiles_per_world=20)
    side = 96 // INSECT_MAP_CELL_PX
    assert tiles.insect_map.shape == (40, side, side) and tiles.insect_map.dtype == np.int8
    pos = tiles.labels == 1
    assert (tiles.insect_map[~pos] == 0).all()  # nothing of an insect reaches a negative
    marked = (tiles.insect_map[pos] == MAP_INSECT).sum(axis=(1, 2))
    # Each showing insect marks its centre's cell; neighbours may share a cell.
    assert (marked >= 1).all() and (marked <= tiles.insects[pos]).all()
    assert (marked >= 0.5 * tiles.insects[pos]).mean() > 0.9
    assert (tiles.insect_map[pos] == MAP_IGNORE).any()


def test_insect_map_cells():
    from sitl.world.tiles import insect_map

    one = insect_map(
        8,
        (np.array([13.0]), np.array([2.0])),
        (np.array([10.0]), np.array([0.0]), np.array([16.0]), np.array([3.0])),
    )
    assert one[0, 3] == 1  # pixel (u 13, v 2) is in cell (row 0, column 3)
    assert set(np.unique(one[0:2, 2:5])) == {-1, 1} and one[3, 3] == 0
    assert (one[:, 6:] == 0).all()


def test_dense_young_hoppers_make_a_positive_tile():
    from sitl.world.tiles import POSITIVE_DENSE_MIN_INSECTS, POSITIVE_MIN_INSECTS, is_positive

    assert is_positive((POSITIVE_MIN_INSECTS, POSITIVE_MIN_INSECTS))
    assert not is_positive((POSITIVE_DENSE_MIN_INSECTS - 1, POSITIVE_MIN_INSECTS - 1))
    assert is_positive((POSITIVE_DENSE_MIN_INSECTS, 0))  # a band of 2 px 3rd instars
