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
