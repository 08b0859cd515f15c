"""The vehicle's camera: mission triggers render frames of the world and every link hears
CAMERA_IMAGE_CAPTURED with the frame's pose and file, as from PX4's camera feedback."""

import math
from pathlib import Path

import numpy as np
from test_vehicle_server import Gcs

from flightstack.camera import DEFAULT_CAMERA
from flightstack.geodetic import DEFAULT_HOME, geodetic_to_ned, ned_to_geodetic
from sitl.mavlink.link import Link
from sitl.mavlink.server import VehicleServer
from sitl.mavlink.telemetry import ONBOARD_RATES_HZ
from sitl.mavlink.transport import LoopbackTransport
from sitl.pacing import Pacer
from sitl.runner import VehicleRunner, fly_plan
from sitl.vehicle import mission_items as mi
from sitl.vehicle.simulator import Simulator, SimulatorConfig
from sitl.world import CameraPayload, generate_world, read_captures


def _item(seq: int, command: int, n: float = 0.0, e: float = 0.0, alt: float = 12.0, **p):
    lat, lon, _ = ned_to_geodetic(np.array([n, e, 0.0]), DEFAULT_HOME)
    params = [p.get(f"p{i}", 0.0) for i in range(1, 4)] + [math.nan]
    x, y = round(lat * 1e7), round(lon * 1e7)
    if command in (mi.IMAGE_START_CAPTURE, mi.DO_SET_CAM_TRIGG_DIST):
        return mi.MissionItem(seq, mi.FRAME_MISSION, command, 0, 1, *params, 0, 0, 0.0)
    return mi.MissionItem(seq, mi.FRAME_GLOBAL_RELATIVE_ALT_INT, command, 0, 1, *params, x, y, alt)


def test_mission_triggers_render_frames_and_announce_them(tmp_path: Path) -> None:
    area = np.array([[-40.0, -40.0], [40.0, -40.0], [40.0, 40.0], [-40.0, 40.0]])
    payload = CameraPayload(generate_world(5, area), DEFAULT_CAMERA, tmp_path, DEFAULT_HOME)
    sim = Simulator(SimulatorConfig(seed=3), payload)
    ours, theirs = LoopbackTransport.pair()
    server = VehicleServer(sim, [Link("onboard", ours, 1, rates_hz=dict(ONBOARD_RATES_HZ))])
    items = (
        _item(0, mi.NAV_TAKEOFF),
        _item(1, mi.DO_SET_CAM_TRIGG_DIST, p1=6.0),
        _item(2, mi.NAV_WAYPOINT, n=20.0),
        _item(3, mi.DO_SET_CAM_TRIGG_DIST, p1=0.0),
        _item(4, mi.NAV_LAND, n=20.0),
    )
    gcs = Gcs(theirs)
    announced = []

    def listen() -> bool:
        announced.extend(m for m in gcs.messages() if m.get_type() == "CAMERA_IMAGE_CAPTURED")
        return False

    runner = VehicleRunner(sim, server, Pacer(0.0))
    report = fly_plan(runner, items)
    payload.close()
    runner.run(listen, 0.1)  # the frames finished after landing are announced too
    assert report.ok, report.reason

    records = read_captures(tmp_path)
    assert 3 <= len(records) <= 5  # 20 m at one frame per 6 m, plus the first at the start
    assert [m.image_index for m in announced] == [r.image_index for r in records]
    for message, record in zip(announced, records, strict=True):
        assert message.capture_result == 1
        url = message.file_url.decode() if isinstance(message.file_url, bytes) else message.file_url
        assert Path(url.removeprefix("file://")).is_file()
        assert message.lat == round(record.lat_deg * 1e7)
        assert abs(message.relative_alt / 1000 - 12.0) < 1.0
        # The pose logged is the estimate, within centimetres of the truth it was shot from.
        est = np.array(record.position_ned_m)
        assert np.linalg.norm(est - np.array(record.truth_position_ned_m)) < 0.3
        lat, lon = message.lat * 1e-7, message.lon * 1e-7
        ned = geodetic_to_ned(lat, lon, DEFAULT_HOME.alt_m, DEFAULT_HOME)
        assert abs(ned[0] - est[0]) < 0.05 and abs(ned[1] - est[1]) < 0.05
