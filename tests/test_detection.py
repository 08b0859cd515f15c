"""Tiling, pixel → ground geolocation, merging, the online detector and its outputs."""

import csv
import json
import math
import xml.etree.ElementTree as ET

import cv2
import numpy as np
import pytest

from flightstack.camera import DEFAULT_CAMERA, Camera, ground_points_ned, project_ned
from flightstack.frames import quat_from_euler
from flightstack.geodetic import DEFAULT_HOME, ned_to_geodetic
from mission.classifier import Classifier
from mission.detection import (
    DetectionError,
    FrameDetector,
    FramePose,
    OnlineDetector,
    TileDetection,
    cut_tiles,
    merge_detections,
    point_detections,
    pose_from_record,
    tile_origins,
)
from mission.detections_io import DetectionLog, read_log, write_products
from sitl.world import PatchSpec, generate_world, render_frame

SMALL = Camera("test 512", 6.17, 4.63, 8.0, 512, 384)


class RedTiles:
    """A stand-in classifier for the geometry tests: a tile is positive if it holds red."""

    def predict_tiles(self, tiles: np.ndarray, batch: int = 8) -> np.ndarray:
        red = (tiles[..., 0] > 200) & (tiles[..., 1] < 60)
        return red.any(axis=(1, 2)).astype(float)


def test_tiles_cover_the_frame():
    origins = tile_origins(2048, 1536)
    assert len(origins) == 16 * 12
    odd = tile_origins(300, 200)
    assert {tuple(o) for o in odd} == {(0, 0), (128, 0), (172, 0), (0, 72), (128, 72), (172, 72)}
    frame = np.random.default_rng(0).integers(0, 255, (200, 300, 3), dtype=np.uint8)
    tiles = cut_tiles(frame, odd)
    assert np.array_equal(tiles[2], frame[0:128, 172:300])
    with pytest.raises(DetectionError, match="smaller than one 128 tile"):
        tile_origins(100, 300)


@pytest.mark.parametrize("roll_deg, pitch_deg, yaw_deg", [(0, 0, 0), (4, -3, 37), (-6, 5, 200)])
def test_positive_tile_is_geolocated_through_the_pinhole(roll_deg, pitch_deg, yaw_deg):
    frame = np.full((384, 512, 3), 180, np.uint8)
    frame[300:306, 200:206] = (255, 0, 0)  # inside the tile at u 128..255, v 256..383
    q = quat_from_euler(math.radians(roll_deg), math.radians(pitch_deg), math.radians(yaw_deg))
    pose = FramePose(3, 5_000_000, np.array([10.0, -4.0, -30.0]), q)
    result = FrameDetector(RedTiles(), SMALL, threshold=0.5).detect(frame, pose, "f.png")  # type: ignore[arg-type]
    assert len(result.detections) == 1 and result.tiles == 12
    d = result.detections[0]
    assert d.bbox_px == (128, 256, 256, 384)
    truth = ground_points_ned(SMALL, pose.position_ned_m, q, np.array([[191.5, 319.5]]))[0]
    assert d.ground_ne_m == pytest.approx((truth[0], truth[1]), abs=1e-6)
    back = project_ned(SMALL, pose.position_ned_m, q, np.array([[*d.ground_ne_m, 0.0]]))[0]
    assert back == pytest.approx([191.5, 319.5], abs=1e-6)
    gsd = SMALL.gsd_m(30.0)
    assert d.footprint().area == pytest.approx((128 * gsd) ** 2, rel=0.1)
    lat, lon, _ = ned_to_geodetic(np.array([*d.ground_ne_m, 0.0]), DEFAULT_HOME)
    assert (d.lat_deg, d.lon_deg) == pytest.approx((lat, lon), abs=1e-9)


def test_frame_checks():
    detector = FrameDetector(RedTiles(), SMALL, threshold=0.5)  # type: ignore[arg-type]
    pose = FramePose(0, 0, np.array([0.0, 0.0, -30.0]), np.array([1.0, 0, 0, 0]))
    with pytest.raises(DetectionError, match="512×384"):
        detector.detect(np.zeros((100, 512, 3), np.uint8), pose, "short.jpg")
    under = FramePose(0, 0, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0, 0, 0]))
    with pytest.raises(DetectionError, match="not above the ground"):
        detector.detect(np.zeros((384, 512, 3), np.uint8), under)
    with pytest.raises(DetectionError, match="bad q_frd_to_ned"):
        FramePose(0, 0, np.zeros(3), np.array([2.0, 0, 0, 0]))


def test_pose_from_mavlink_like_record():
    record = {"image_index": 7, "lat_deg": DEFAULT_HOME.lat_deg + 1e-4,
              "lon_deg": DEFAULT_HOME.lon_deg, "relative_alt_m": 30.0,
              "q": [1.0, 0.0, 0.0, 0.0], "time_usec": 12}  # fmt: skip
    pose = pose_from_record(record)
    assert pose.position_ned_m[0] == pytest.approx(11.06, abs=0.02)
    assert pose.position_ned_m[2] == pytest.approx(-30.0, abs=1e-3)
    with pytest.raises(DetectionError, match="no attitude"):
        pose_from_record({"image_index": 1, "position_ned_m": [0, 0, -30]})


def detection(n, e, frame, side=1.4, conf=0.9):
    h = side / 2
    quad = ((n - h, e - h), (n - h, e + h), (n + h, e + h), (n + h, e - h))
    return TileDetection(frame, f"f{frame}.jpg", frame * 1_000_000, (0, 0, 128, 128), conf,
                         (n, e), quad, 0.0, 0.0, side / 128, 30.0, 10)  # fmt: skip


def test_overlapping_frames_merge_into_one_patch():
    dets = [detection(0, 0, 1), detection(0.5, 0.3, 2), detection(1.4, 0, 2),
            detection(20, 20, 3)]  # fmt: skip
    patches = merge_detections(dets)
    assert [len(p.detections) for p in patches] == [3]
    assert patches[0].frames == [1, 2]
    assert patches[0].supported and patches[0].support == 3
    assert patches[0].polygon_ne_m.geom_type == "Polygon"
    assert patches[0].area_m2 == pytest.approx(patches[0].polygon_ne_m.area)
    # The lone tile in a lone frame is a point detection, at half its tile's confidence.
    points = point_detections(dets)
    assert len(points) == 1 and not points[0].supported
    assert points[0].centroid_ne_m == pytest.approx((20, 20))
    assert points[0].confidence == pytest.approx(0.45)
    assert len(merge_detections(dets, min_support=1)) == 2
    # Tiles 0.3 m apart are linked (link 0.5 m), 0.8 m apart are not.
    assert len(merge_detections([detection(0, 0, 1), detection(1.7, 0, 1)])) == 1
    assert len(merge_detections([detection(0, 0, 1), detection(2.2, 0, 1)])) == 0
    assert len(point_detections([detection(0, 0, 1), detection(2.2, 0, 1)])) == 2
    # The same ground positive in two frames is support too.
    assert len(merge_detections([detection(0, 0, 1), detection(0.2, 0.1, 2)])) == 1
    # Support without a sure tile is two weak tiles: a point detection, not a patch.
    weak = [detection(0, 0, 1, conf=0.6), detection(1.4, 0, 1, conf=0.7)]
    assert merge_detections(weak) == []
    assert [p.confidence for p in point_detections(weak)] == [pytest.approx(0.35)]
    assert len(merge_detections([*weak, detection(0, 1.4, 1, conf=0.95)])) == 1


@pytest.fixture(scope="module")
def swarm_world():
    area = np.array([[0.0, 0.0], [40.0, 0.0], [40.0, 40.0], [0.0, 40.0]])
    spec = PatchSpec("adult", "gregarious", 50.0, centre_ne_m=(20.0, 22.0), area_m2=12.0)
    return generate_world(77, area, patches=[spec])


def test_rendered_swarm_is_found_where_it_is(swarm_world):
    truth = swarm_world.patches[0]
    pos = np.array([18.0, 20.0, -30.0])
    q = quat_from_euler(math.radians(2), math.radians(-1), math.radians(30))
    frame = render_frame(swarm_world, DEFAULT_CAMERA, pos, q, np.random.default_rng(1))
    detector = FrameDetector(Classifier.load(), DEFAULT_CAMERA, swarm_world.home)
    result = detector.detect(frame, FramePose(0, 0, pos, q))
    patches = merge_detections(result.detections)
    assert len(patches) >= 1
    main = max(patches, key=lambda p: p.area_m2)
    n, e = main.centroid_ne_m
    assert math.hypot(n - truth.centroid_ne_m[0], e - truth.centroid_ne_m[1]) < 1.0
    assert truth.area_m2 < main.area_m2 < 4 * truth.area_m2
    assert main.density_per_m2 > 5.0


def test_online_detector_keeps_going_past_a_bad_frame(tmp_path, swarm_world):
    classifier = Classifier.load()
    pos = np.array([20.0, 22.0, -30.0])
    q = np.array([1.0, 0.0, 0.0, 0.0])
    frame = render_frame(swarm_world, DEFAULT_CAMERA, pos, q)
    cv2.imwrite(str(tmp_path / "a.jpg"), frame[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 92])
    (tmp_path / "b.jpg").write_bytes(b"\xff\xd8\xff broken")
    records = [
        {"image_index": 0, "file_name": "a.jpg", "position_ned_m": pos, "q_frd_to_ned": q,
         "time_usec": 1_767_225_600_000_000},
        {"image_index": 1, "file_name": "b.jpg", "position_ned_m": pos, "q_frd_to_ned": q},
        {"image_index": 2, "file_name": "gone.jpg", "position_ned_m": pos, "q_frd_to_ned": q},
        {"image_index": 3, "file_name": "a.jpg", "position_ned_m": pos, "q_frd_to_ned": q,
         "time_usec": 1_767_225_601_000_000},
    ]  # fmt: skip
    out = tmp_path / "out"
    with DetectionLog(out) as log:
        online = OnlineDetector(FrameDetector(classifier, home=swarm_world.home), tmp_path, log)
        found = [online.add_frame(r) for r in records]
        # Durable as found: the log already holds frame 0 before the run ends.
        assert read_log(log.path).frames[0].pose.image_index == 0
    assert len(found[0]) > 0 and found[1] == [] and found[2] == []
    assert [f[0] for f in online.failures] == [1, 2]
    assert "b.jpg: not a readable image" in online.failures[0][2]
    contents = read_log(out / "detections.jsonl")
    assert [f.pose.image_index for f in contents.frames] == [0, 3]
    assert [f.image_index for f in contents.failures] == [1, 2]
    assert [d.to_json() for d in contents.detections] == [d.to_json() for d in online.detections]
    # A crash mid-line leaves a torn last line: the log still reads.
    with (out / "detections.jsonl").open("a") as f:
        f.write('{"kind": "frame", "image_')
    assert len(read_log(out / "detections.jsonl").frames) == 2

    patches = online.patches()
    paths = write_products(out, contents.frames, patches, swarm_world.home,
                           [p.polygon_ne_m for p in swarm_world.patches])  # fmt: skip
    doc = json.loads(paths["geojson"].read_text())
    kinds = [f["properties"]["kind"] for f in doc["features"]]
    assert kinds.count("detection") == len(online.detections)
    assert kinds.count("infested_area") == len(patches) >= 1
    for feature in doc["features"]:
        geom = feature["geometry"]
        if geom["type"] == "Point":
            lon, lat = geom["coordinates"]
            assert abs(lat - DEFAULT_HOME.lat_deg) < 1e-3 and abs(lon - DEFAULT_HOME.lon_deg) < 1e-3
            props = feature["properties"]
            assert {"confidence", "frame", "time_usec", "date", "err_m"} <= set(props)
        if geom["type"] == "Polygon":
            ring = np.array(geom["coordinates"][0])
            x, y = ring[:, 0], ring[:, 1]
            assert np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]) > 0  # counter-clockwise (RFC 7946)
            assert feature["properties"]["density_class"] == "group"
    rows = list(csv.DictReader(paths["csv"].open()))
    assert len(rows) == len(patches)
    assert rows[0]["date"] == "2026-01-01" and rows[0]["density_class"] == "group"
    assert {"date", "time", "latitude", "longitude", "stage", "density_class", "area_m2"} <= set(
        rows[0]
    )
    root = ET.parse(paths["kml"]).getroot()
    assert len(root.findall(".//{http://www.opengis.net/kml/2.2}Polygon")) == len(patches)
    assert paths["map"].read_bytes()[:4] == b"\x89PNG"
