"""The survey report from an outcome without a flight: "no locusts found", offline HTML,
and the page rendered to PNG by a real headless Chromium (tools/render_report.py)."""

import json
import re
import sys
import time
from pathlib import Path

import pytest

from flightstack.geodetic import DEFAULT_HOME
from flightstack.survey.orchestrator import SurveyOutcome
from flightstack.survey.report import write_report
from flightstack.survey.scenario import Scenario, load_scenario_area, plan

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import render_report

CHROMIUM = Path(render_report.DEFAULT_BROWSER)


def empty_world_outcome(out: Path) -> SurveyOutcome:
    """A survey over a world with no locusts that took no frame (vehicle stopped early)."""
    s = Scenario(out_dir=out)
    area = load_scenario_area(s)
    outcome = SurveyOutcome(s, area, plan(s, area, DEFAULT_HOME), DEFAULT_HOME, out,
                            time.monotonic())  # fmt: skip
    truth = out / "frames" / "ground_truth.geojson"
    truth.parent.mkdir(parents=True)
    truth.write_text(json.dumps({"type": "FeatureCollection", "features": []}))
    outcome.truth_file = truth
    outcome.status = "flown"
    outcome.complete = True
    return outcome


def test_a_world_without_locusts_reports_that_none_were_found(tmp_path):
    summary = write_report(empty_world_outcome(tmp_path))
    page = (tmp_path / "report.html").read_text()
    assert "No locusts were found" in page
    assert "this world has no locust patches" in page
    assert summary["patches"] == 0 and summary["true_patches_scored"] == 0
    assert "data:image/png;base64," in page  # the map, embedded
    assert not re.search(r"(src|href)=['\"]https?:", page)
    for name in ("detections.geojson", "detections.csv", "detections.kml", "summary.json"):
        assert (tmp_path / name).is_file()
    header = (tmp_path / "detections.csv").read_text().splitlines()[0]
    assert header.startswith("date,time,latitude,longitude")


@pytest.mark.skipif(not CHROMIUM.is_file(), reason=f"{CHROMIUM} is not installed")
def test_the_report_renders_in_headless_chromium(tmp_path):
    write_report(empty_world_outcome(tmp_path))
    figures = render_report.render(tmp_path / "report.html", tmp_path / "report.png",
                                   1280, 2000, timeout_s=120)  # fmt: skip
    assert (figures["width"], figures["height"]) == (1280, 2000)
    # A blank page compresses to a few kB; the rendered report's text and map do not.
    assert figures["bytes"] > 40_000


def test_the_render_tool_fails_cleanly_without_a_browser(tmp_path, capsys):
    (tmp_path / "report.html").write_text("<html></html>")
    code = render_report.main([str(tmp_path), "--browser", str(tmp_path / "no-browser")])
    err = capsys.readouterr().err
    if CHROMIUM.is_file():  # the default browser is found instead
        assert code == 0
    else:
        assert code == 1 and "no Chromium" in err


def test_geolocation_is_scored_against_the_part_of_a_patch_the_frames_imaged(tmp_path):
    import numpy as np

    from flightstack.geodetic import ned_to_geodetic
    from flightstack.survey.report import detection_metrics
    from mission.detection import FramePose, FrameResult, TileDetection

    outcome = empty_world_outcome(tmp_path)
    # A 20 × 10 m patch at N 40-60, E 20-30; the only frame saw N 40-50 of it.
    square = [(40.0, 20.0), (60.0, 20.0), (60.0, 30.0), (40.0, 30.0)]
    ring = [[ned_to_geodetic(np.array([n, e, 0.0]), DEFAULT_HOME)[1::-1] for n, e in square]]
    ring[0] = [[float(lon), float(lat)] for lon, lat in ring[0]] + [ring[0][0]]
    feature = {"type": "Feature", "geometry": {"type": "Polygon", "coordinates": ring},
               "properties": {"patch_id": 0, "stage": "adult", "phase": "gregarious",
                              "density_per_m2": 50.0, "area_m2": 200.0}}  # fmt: skip
    outcome.truth_file.write_text(json.dumps({"type": "FeatureCollection", "features": [feature]}))
    pose = FramePose(0, 0, np.array([40.0, 25.0, -30.0]), np.array([1.0, 0.0, 0.0, 0.0]))

    def tile(n0: int, e0: int) -> TileDetection:
        quad = ((n0, e0), (n0 + 2, e0), (n0 + 2, e0 + 2), (n0, e0 + 2))
        return TileDetection(0, "f.jpg", 0, (0, 0, 128, 128), 0.99, (n0 + 1, e0 + 1), quad,
                             0.0, 0.0, 0.0113, 30.0, 20)  # fmt: skip

    seen = [tile(n, e) for n in range(40, 50, 2) for e in range(20, 30, 2)]
    footprint = ((30.0, 10.0), (50.0, 10.0), (50.0, 40.0), (30.0, 40.0))
    outcome.frames.append(FrameResult(pose, "f.jpg", 192, seen, footprint))
    det = detection_metrics(outcome)
    row = det["patches"][0]
    assert row["detected"] and row["imaged_pct"] == pytest.approx(50.0)
    assert row["geoloc_err_m"] == pytest.approx(0.0, abs=1e-3)  # N 45, E 25 both
    assert row["geoloc_whole_err_m"] == pytest.approx(5.0, abs=1e-3)  # the whole's N 50
    assert det["geoloc_whole_p95_m"] == pytest.approx(5.0, abs=1e-3)
