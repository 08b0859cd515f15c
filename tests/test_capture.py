"""Captures on disk (JPEG + EXIF GPS + captures.jsonl) and the camera payload."""

import numpy as np
import piexif
import pytest

from flightstack.camera import Camera
from flightstack.geodetic import DEFAULT_HOME, Home, ned_to_geodetic
from flightstack.state import VehicleState
from sitl.world import (
    CAPTURES_FILE,
    CameraPayload,
    CaptureError,
    CaptureRecord,
    generate_world,
    read_captures,
    read_exif_gps,
    write_capture,
)
from sitl.world.capture import camera_dict

SMALL = Camera("test 320", 6.17, 4.63, 8.0, 320, 240)
AREA = np.array([[-40.0, -40.0], [-40.0, 40.0], [40.0, 40.0], [40.0, -40.0]])


def record(index: int, lat: float = 9.6001, lon: float = 41.85, alt: float = 1230.0):
    return CaptureRecord(
        image_index=index,
        time_usec=1_000_000 * index,
        file_name=f"frame_{index:05d}.jpg",
        lat_deg=lat,
        lon_deg=lon,
        alt_msl_m=alt,
        relative_alt_m=30.0,
        position_ned_m=(1.0, 2.0, -30.0),
        q_frd_to_ned=(1.0, 0.0, 0.0, 0.0),
        truth_position_ned_m=(1.1, 2.1, -30.2),
        truth_q_frd_to_ned=(1.0, 0.0, 0.0, 0.0),
        camera=camera_dict(SMALL),
        time_utc_usec=1_767_247_200_250_000 + 1_000_000 * index,
    )


def test_exif_gps_reads_back(tmp_path):
    image = np.full((48, 64, 3), 128, np.uint8)
    path = write_capture(tmp_path, record(0, -12.3456789, -71.9876543, 3400.5), image)
    lat, lon, alt = read_exif_gps(path)
    assert lat == pytest.approx(-12.3456789, abs=1e-7)
    assert lon == pytest.approx(-71.9876543, abs=1e-7)
    assert alt == pytest.approx(3400.5, abs=1e-3)
    gps = piexif.load(str(path))["GPS"]
    assert gps[piexif.GPSIFD.GPSLatitudeRef] == b"S"
    assert gps[piexif.GPSIFD.GPSLongitudeRef] == b"W"
    assert gps[piexif.GPSIFD.GPSDateStamp] == b"2026:01:01"
    assert gps[piexif.GPSIFD.GPSTimeStamp][:2] == ((6, 1), (0, 1))
    assert not list(tmp_path.glob("*.part"))


def test_records_round_trip_and_rebuild_the_camera(tmp_path):
    image = np.zeros((24, 32, 3), np.uint8)
    for i in range(3):
        write_capture(tmp_path, record(i), image)
    back = read_captures(tmp_path)
    assert back == [record(i) for i in range(3)]
    assert back[0].camera_model() == SMALL
    assert all((tmp_path / r.file_name).is_file() for r in back)


def test_a_truncated_last_line_is_skipped_and_other_damage_is_named(tmp_path):
    image = np.zeros((24, 32, 3), np.uint8)
    for i in range(2):
        write_capture(tmp_path, record(i), image)
    log = tmp_path / CAPTURES_FILE
    text = log.read_text()
    log.write_text(text + record(2).to_json()[:40])
    assert [r.image_index for r in read_captures(tmp_path)] == [0, 1]
    lines = text.splitlines()
    log.write_text(lines[0][:30] + "\n" + lines[1] + "\n")
    with pytest.raises(CaptureError, match=r"captures.jsonl:1"):
        read_captures(tmp_path)
    with pytest.raises(CaptureError, match="cannot read"):
        read_captures(tmp_path / "missing")


def test_bad_images_are_refused(tmp_path):
    with pytest.raises(CaptureError, match="uint8 RGB"):
        write_capture(tmp_path, record(0), np.zeros((4, 4), np.float32))


def state(n: float, e: float, d: float) -> VehicleState:
    s = VehicleState()
    s.pos_ned_m = np.array([n, e, d])
    return s


def test_the_payload_writes_frames_in_the_background_and_reports_failures(tmp_path):
    world = generate_world(4, AREA)
    home = Home(DEFAULT_HOME.lat_deg, DEFAULT_HOME.lon_deg, DEFAULT_HOME.alt_m)
    with CameraPayload(world, SMALL, tmp_path, home) as payload:
        indices = [
            payload.capture(1.0, state(0.5, 0.0, -30.0), state(0.0, 0.0, -30.0)),
            payload.capture(2.0, state(5.0, 0.0, -30.0), state(5.0, 0.0, 2.0)),  # underground
            payload.capture(3.0, state(10.0, 0.0, -29.0), state(10.0, 0.0, -29.0)),
        ]
    assert indices == [0, 1, 2]
    done = payload.completed()
    assert [r.image_index for r in done] == [0, 2]
    assert payload.completed() == []
    (failure,) = payload.failed()
    assert failure.image_index == 1 and "above the ground" in failure.reason
    assert read_captures(tmp_path) == done
    first = done[0]
    assert first.position_ned_m == (0.5, 0.0, -30.0)  # the estimate is logged ...
    assert first.truth_position_ned_m == (0.0, 0.0, -30.0)  # ... the truth kept apart
    lat, lon, _ = ned_to_geodetic(np.array([0.5, 0.0, -30.0]), home)
    assert (first.lat_deg, first.lon_deg) == pytest.approx((lat, lon))
    assert first.alt_msl_m == pytest.approx(home.alt_m + 30.0)
    assert first.relative_alt_m == pytest.approx(30.0)
    assert read_exif_gps(tmp_path / first.file_name)[0] == pytest.approx(lat, abs=1e-7)
    with pytest.raises(CaptureError, match="closed"):
        payload.capture(4.0, state(0, 0, -30), state(0, 0, -30))


def test_payload_frames_are_reproducible(tmp_path):
    world = generate_world(4, AREA)
    for run in ("a", "b"):
        with CameraPayload(world, SMALL, tmp_path / run, DEFAULT_HOME) as payload:
            payload.capture(1.0, state(0, 0, -30), state(0, 0, -30))
    a = (tmp_path / "a" / "frame_00000.jpg").read_bytes()
    assert a == (tmp_path / "b" / "frame_00000.jpg").read_bytes()
