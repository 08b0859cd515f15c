"""The survey report: detection metrics against the ground truth, the flight's tracking
metrics, the products (GeoJSON, KML, eLocust-style CSV) and ``report.html``.

Detection metrics follow ``tools/bench_detect.py``: the scored true patches are those of
at least ``MIN_PATCH_M2`` whose centroid lies in the survey area (the world extends 40 m
beyond it, where the camera does not look). A true patch is *recalled* when a detected
infested area comes within 1 m of it; its geolocation error is the distance from the
centroid of the union of the detected areas that touch it to the centroid of the part of
the true patch that the frames imaged (what any detection could locate: a patch reaching
beyond every frame's footprint is only seen in part). The distance to the whole patch's
centroid is reported beside it (``geoloc_whole_*``). Precision is the share of detected
areas within 1 m of any true patch (inside the area or not).

``report.html`` is self-contained: inline CSS, every figure a PNG data URI; nothing is
fetched, so it opens offline.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Point, Polygon

from flightstack.geodetic import Home, geodetic_to_ned
from flightstack.survey.orchestrator import SurveyOutcome
from flightstack.survey.scenario import area_local_ned, survey_points_ned

MIN_PATCH_M2 = 10.0
TOUCH_M = 1.0
REPORT_NAME = "report.html"


@dataclass(frozen=True)
class TruePatch:
    patch_id: int
    polygon_ne_m: np.ndarray
    centroid_ne_m: tuple[float, float]
    area_m2: float
    density_per_m2: float
    stage: str
    phase: str
    count: int

    @property
    def kind(self) -> str:
        return f"{self.phase} {self.stage}"


def read_truth(path: Path, home: Home) -> list[TruePatch]:
    """The ground-truth GeoJSON the vehicle's world writes (docs/world.md), N/E around home."""
    doc = json.loads(path.read_text())
    out: list[TruePatch] = []
    for feat in doc.get("features", []):
        props = feat.get("properties", {})
        ring = feat["geometry"]["coordinates"][0]
        pts = np.array([geodetic_to_ned(lat, lon, home.alt_m, home)[:2] for lon, lat in ring])
        if len(pts) > 1 and np.allclose(pts[0], pts[-1]):
            pts = pts[:-1]
        poly = Polygon(pts)
        c = poly.centroid
        out.append(
            TruePatch(
                int(props.get("patch_id", len(out))),
                pts,
                (float(c.x), float(c.y)),
                float(props.get("area_m2", poly.area)),
                float(props.get("density_per_m2", math.nan)),
                str(props.get("stage", "?")),
                str(props.get("phase", "?")),
                int(props.get("count", 0)),
            )
        )
    return out


def detection_metrics(outcome: SurveyOutcome) -> dict[str, Any]:
    """Recall, precision and geolocation error against the ground truth (module doc)."""
    patches = outcome.patches()
    out: dict[str, Any] = {"available": False, "detected_areas": len(patches)}
    if outcome.truth_file is None:
        out["reason"] = (
            "no ground truth (an external vehicle)"
            if outcome.scenario.connect
            else "the vehicle wrote no ground truth"
        )
        return out
    try:
        truth = read_truth(outcome.truth_file, outcome.home)
    except (OSError, ValueError, KeyError, IndexError, TypeError) as exc:
        out["reason"] = f"unreadable ground truth {outcome.truth_file}: {exc}"
        return out
    area = area_local_ned(outcome.area, outcome.home)
    imaged = shapely.union_all([Polygon(f.footprint_ne_m) for f in outcome.frames])
    detected = [p.polygon_ne_m for p in patches]
    tree = shapely.STRtree(detected) if detected else None
    hit_any = np.zeros(len(detected), dtype=bool)
    rows, errors, whole_errors = [], [], []
    scored = recalled = 0
    for t in truth:
        shape = Polygon(t.polygon_ne_m)
        hits = (
            [int(h) for h in tree.query(shape.buffer(TOUCH_M), predicate="intersects")]
            if tree
            else []
        )
        hit_any[hits] = True
        inside = bool(area.contains(Point(t.centroid_ne_m)))
        is_scored = inside and t.area_m2 >= MIN_PATCH_M2
        row: dict[str, Any] = {
            "patch_id": t.patch_id,
            "kind": t.kind,
            "area_m2": round(t.area_m2, 1),
            "density_per_m2": round(t.density_per_m2, 2),
            "in_area": inside,
            "scored": is_scored,
            "detected": bool(hits),
        }
        seen = shape.intersection(imaged)
        row["imaged_pct"] = round(100.0 * seen.area / shape.area, 1)
        if hits:
            union = shapely.union_all([detected[h] for h in hits])
            c = union.centroid
            whole = math.hypot(c.x - t.centroid_ne_m[0], c.y - t.centroid_ne_m[1])
            err = c.distance(seen.centroid) if seen.area > 0.0 else whole
            row["geoloc_err_m"] = round(err, 3)
            row["geoloc_whole_err_m"] = round(whole, 3)
            row["detected_area_m2"] = round(float(union.area), 1)
            row["estimated_density_per_m2"] = round(
                float(np.mean([patches[h].density_per_m2 for h in hits])), 2
            )
            if is_scored:
                errors.append(err)
                whole_errors.append(whole)
        if is_scored:
            scored += 1
            recalled += bool(hits)
        rows.append(row)
    out.update(
        available=True,
        true_patches=len(truth),
        scored_patches=scored,
        recalled=recalled,
        patch_recall=round(recalled / scored, 4) if scored else None,
        precision=round(float(hit_any.mean()), 4) if detected else None,
        false_areas=int((~hit_any).sum()),
        geoloc_p95_m=round(float(np.percentile(errors, 95)), 3) if errors else None,
        geoloc_median_m=round(float(np.median(errors)), 3) if errors else None,
        geoloc_max_m=round(float(np.max(errors)), 3) if errors else None,
        geoloc_whole_p95_m=(
            round(float(np.percentile(whole_errors, 95)), 3) if whole_errors else None
        ),
        patches=rows,
        _truth=truth,
    )
    return out


def flight_metrics(outcome: SurveyOutcome, figures_dir: Path) -> dict[str, Any]:
    """Tracking and loop-timing metrics and the companion's figures, from flight.csv."""
    from flightstack.companion.records import read_flight_csv
    from flightstack.companion.report import timing_metrics, tracking_metrics, write_figures

    path = (outcome.flight_dir or outcome.out_dir) / "flight.csv"
    if not path.is_file():
        return {"available": False, "reason": "no flight log (the vehicle never flew)"}
    try:
        columns = read_flight_csv(path)
    except (OSError, ValueError, KeyError) as exc:
        return {"available": False, "reason": f"unreadable flight log {path}: {exc}"}
    if not len(columns.get("time_s", [])):
        return {"available": False, "reason": "the flight log is empty"}
    out: dict[str, Any] = {"available": True, "log": str(path)}
    out.update(tracking_metrics(columns, 5.0))
    out.update(timing_metrics(columns, 100.0))
    files = write_figures(columns, figures_dir, "survey flight")
    out["figures"] = [str(f) for f in files]
    out["_columns"] = columns
    return out


def _png(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


def survey_map(
    outcome: SurveyOutcome, det: dict[str, Any], flight: dict[str, Any], path: Path
) -> Path:
    """Area, planned and flown path, frame footprints, detections, detected areas, ground
    truth and inspection passes (east right, north up)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 9))
    ax = fig.add_subplot()
    area = area_local_ned(outcome.area, outcome.home)
    for poly in getattr(area, "geoms", [area]):
        xy = np.asarray(poly.exterior.coords)
        ax.plot(xy[:, 1], xy[:, 0], color="black", lw=1.5, label="survey area")
    for f in outcome.frames:
        fp = np.array([*f.footprint_ne_m, f.footprint_ne_m[0]])
        ax.plot(fp[:, 1], fp[:, 0], color="0.82", lw=0.5, zorder=1)
    planned = survey_points_ned(outcome.survey, outcome.home)
    ax.plot(planned[:, 1], planned[:, 0], "--", color="tab:blue", lw=0.8, label="planned path")
    columns = flight.get("_columns")
    if columns is not None:
        flown = "truth" if np.isfinite(columns["truth_n"]).any() else "est"
        ax.plot(
            columns[f"{flown}_e"],
            columns[f"{flown}_n"],
            color="tab:blue",
            lw=1.2,
            label=f"flown path ({flown})",
        )
    for k, t in enumerate(det.get("_truth", [])):
        ring = np.vstack([t.polygon_ne_m, t.polygon_ne_m[:1]])
        ax.plot(
            ring[:, 1],
            ring[:, 0],
            "--",
            color="tab:green",
            lw=1.3,
            label="true patch" if k == 0 else None,
        )
    for k, p in enumerate(outcome.patches()):
        for g in getattr(p.polygon_ne_m, "geoms", [p.polygon_ne_m]):
            xy = np.asarray(g.exterior.coords)
            ax.fill(
                xy[:, 1],
                xy[:, 0],
                color="tab:red",
                alpha=0.4,
                label="detected area" if k == 0 else None,
            )
    pts = np.array([d.ground_ne_m for d in outcome.detections])
    if len(pts):
        ax.plot(pts[:, 1], pts[:, 0], ".", color="darkred", ms=2, label="positive tiles")
    for k, insp in enumerate(outcome.inspections):
        xy = np.asarray(insp.region(outcome.scenario.inspection.margin_m).exterior.coords)
        ax.plot(
            xy[:, 1],
            xy[:, 0],
            color="tab:orange",
            lw=1.5,
            label="inspection pass" if k == 0 else None,
        )
        ax.annotate(
            str(insp.number + 1),
            (insp.centroid_ne_m[1], insp.centroid_ne_m[0]),
            color="tab:orange",
            fontsize=11,
            weight="bold",
        )
    ax.plot([0], [0], "k^", ms=8, label="home")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east of home (m)")
    ax.set_ylabel("north of home (m)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8, framealpha=0.85)
    ax.set_title(
        f"{len(outcome.frames)} frames, {len(outcome.detections)} positive tiles, "
        f"{len(outcome.patches())} detected areas, {len(outcome.inspections)} inspections"
    )
    fig.tight_layout()
    path.write_bytes(_png(fig))
    return path


def _inspection_rows(outcome: SurveyOutcome, det: dict[str, Any]) -> list[dict[str, Any]]:
    truth: list[TruePatch] = det.get("_truth", [])
    rows = []
    for insp in outcome.inspections:
        match = [t for t in truth if Polygon(t.polygon_ne_m).intersects(insp.region(1.0))]
        density = insp.density_per_m2
        rows.append(
            {
                "inspection": insp.number + 1,
                "centroid_ne_m": [round(v, 2) for v in insp.centroid_ne_m],
                "area_m2_at_confirmation": round(insp.area_m2, 1),
                "frames_at_confirmation": insp.frames_at_confirmation,
                "confidence": round(insp.confidence, 3),
                "confirmed_at_vehicle_s": round(insp.confirmed_at_s, 1),
                "flown": insp.flown,
                "low_pass_frames": len(insp.low_frames),
                "low_pass_detections": len(insp.low_detections),
                "confirmed_by_low_pass": insp.confirmed_low,
                "density_per_m2_low_pass": None if density is None else round(density, 2),
                "true_patch": [t.patch_id for t in match] or None,
                "true_kind": ", ".join(t.kind for t in match) or None,
                "true_density_per_m2": [round(t.density_per_m2, 2) for t in match] or None,
            }
        )
    return rows


def summary_figures(
    outcome: SurveyOutcome, det: dict[str, Any], flight: dict[str, Any]
) -> dict[str, Any]:
    """The key figures (the CLI's JSON line)."""
    f = outcome.flight
    return {
        "complete": outcome.complete,
        "status": outcome.status,
        "interrupted": outcome.interrupted,
        "error": outcome.error,
        "wall_s": round(outcome.wall_s, 1),
        "vehicle_s": round(outcome.vehicle_time_s, 1),
        "patch_recall": det.get("patch_recall"),
        "precision": det.get("precision"),
        "geoloc_p95_m": det.get("geoloc_p95_m"),
        "geoloc_median_m": det.get("geoloc_median_m"),
        "geoloc_whole_p95_m": det.get("geoloc_whole_p95_m"),
        "true_patches_scored": det.get("scored_patches"),
        "recalled": det.get("recalled"),
        "pos_rmse_m": flight.get("pos_rmse_m"),
        "pos_max_m": flight.get("pos_max_m"),
        "att_rmse_deg": flight.get("att_rmse_deg"),
        "metrics_against": flight.get("metrics_against"),
        "photos": len(outcome.captures),
        "failed_photos": outcome.failed_captures,
        "detected_frames": len(outcome.frames),
        "undetected_frames": outcome.undetected_frames,
        "detections": len(outcome.detections),
        "patches": len(outcome.patches()),
        "inspections": len(outcome.inspections),
        "inspected_confirmed": sum(1 for i in outcome.inspections if i.confirmed_low),
        "landed": None if f is None else f.landed,
        "flight_outcome": None if f is None else f.outcome,
        "camera_problems": outcome.camera_problems,
        "world_seed": None if outcome.scenario.connect else outcome.scenario.world_seed,
        "speedup": None if outcome.scenario.connect else outcome.scenario.speedup,
        "out_dir": str(outcome.out_dir),
    }


def write_report(outcome: SurveyOutcome) -> dict[str, Any]:
    """Every product and ``report.html`` in the output folder; the summary figures."""
    from mission.detections_io import write_products
    from mission.export import from_survey, write_geojson, write_kml

    out = outcome.out_dir
    out.mkdir(parents=True, exist_ok=True)
    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    det = detection_metrics(outcome)
    flight = flight_metrics(outcome, figures)
    truth_polys = [t.polygon_ne_m for t in det.get("_truth", [])]
    products = write_products(
        out, outcome.frames, outcome.patches(), outcome.home, truth_polys, make_map=True
    )
    plan_geo = from_survey(outcome.survey)
    write_geojson(plan_geo, out / "survey_plan.geojson")
    write_kml(plan_geo, out / "survey_plan.kml")
    map_png = survey_map(outcome, det, flight, figures / "survey_map.png")
    summary = summary_figures(outcome, det, flight)
    inspections = _inspection_rows(outcome, det)
    files = {k: str(v) for k, v in products.items()}
    files.update(
        survey_plan_geojson=str(out / "survey_plan.geojson"),
        survey_plan_kml=str(out / "survey_plan.kml"),
    )
    for name, rel in (
        ("flight_tlog", "flight/flight.tlog"),
        ("flight_csv", "flight/flight.csv"),
        ("events", "flight/events.jsonl"),
        ("vehicle_tlog", "vehicle/onboard.tlog"),
        ("gcs_tlog", "vehicle/gcs.tlog"),
        ("vehicle_log", "vehicle/sitl.log"),
        ("detection_log", "detections/detections.jsonl"),
        ("ground_truth", "frames/ground_truth.geojson"),
    ):
        if (out / rel).is_file():
            files[name] = str(out / rel)
    summary["report"] = str(out / REPORT_NAME)
    record = {
        "summary": summary,
        "detection": {k: v for k, v in det.items() if not k.startswith("_")},
        "flight": {k: v for k, v in flight.items() if not k.startswith("_")},
        "inspections": inspections,
        "camera": outcome.camera_log,
        "files": files,
    }
    (out / "summary.json").write_text(json.dumps(record, indent=1, default=str) + "\n")
    pngs = [map_png, Path(products["map"])] + [Path(p) for p in flight.get("figures", [])]
    page = render_html(outcome, summary, record, pngs)
    tmp = out / (REPORT_NAME + ".part")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(out / REPORT_NAME)
    return summary


# --- the HTML page ------------------------------------------------------------------------------

_CSS = """
body{font-family:DejaVu Sans,Helvetica,Arial,sans-serif;margin:24px auto;max-width:1180px;
color:#222;line-height:1.4}
h1{font-size:24px;margin-bottom:4px}h2{font-size:18px;border-bottom:1px solid #ccc;
padding-bottom:3px;margin-top:28px}
table{border-collapse:collapse;margin:8px 0;font-size:13px}
td,th{border:1px solid #ccc;padding:3px 8px;text-align:left;vertical-align:top}
th{background:#f2f2f2}.banner{padding:10px 14px;border-radius:4px;margin:12px 0;
font-weight:bold}.ok{background:#e3f4e3;border:1px solid #7c7}.bad{background:#fde7e2;
border:1px solid #e88}.kpi{display:inline-block;margin:6px 14px 6px 0;padding:8px 12px;
border:1px solid #ddd;border-radius:4px;min-width:120px}.kpi b{display:block;font-size:20px}
img{max-width:100%;border:1px solid #ddd;margin:6px 0}.small{font-size:12px;color:#555}
code{background:#f4f4f4;padding:0 3px}
"""


def _fmt(value: Any, unit: str = "", pct: bool = False) -> str:
    if value is None:
        return "n/a"
    if pct:
        return f"{100 * float(value):.1f} %"
    if isinstance(value, float):
        return f"{value:.3g}{unit}" if abs(value) < 1000 else f"{value:.0f}{unit}"
    return f"{value}{unit}"


def _table(rows: list[dict[str, Any]], columns: list[str] | None = None) -> str:
    if not rows:
        return "<p class='small'>none</p>"
    cols = columns or list(rows[0])
    head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(_cell(r.get(c)))}</td>" for c in cols) + "</tr>"
        for r in rows
    )
    return f"<table><tr>{head}</tr>{body}</table>"


def _cell(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, list):
        return ", ".join(_cell(x) for x in v)
    return str(v)


def _img(path: Path, alt: str) -> str:
    if not path.is_file():
        return ""
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f"<img alt='{html.escape(alt)}' src='data:image/png;base64,{data}'>"


def render_html(
    outcome: SurveyOutcome, summary: dict[str, Any], record: dict[str, Any], pngs: list[Path]
) -> str:
    s = outcome.scenario
    det, flight = record["detection"], record["flight"]
    if outcome.complete:
        banner = "<div class='banner ok'>Survey complete.</div>"
    else:
        why = outcome.interrupted or outcome.error or outcome.status
        if outcome.undetected_frames:
            why += f"; {outcome.undetected_frames} frames were not detected"
        banner = (
            f"<div class='banner bad'>INCOMPLETE: {html.escape(str(why))}. "
            "What was found up to then is below.</div>"
        )
    if not outcome.patches():
        found = "<p><b>No locusts were found</b> in the frames taken.</p>"
        if det.get("available") and det.get("true_patches") == 0:
            found += "<p>(The ground truth agrees: this world has no locust patches.)</p>"
    else:
        found = (
            f"<p>{len(outcome.patches())} infested areas detected from "
            f"{len(outcome.detections)} positive tiles in {len(outcome.frames)} frames.</p>"
        )
    kpis = [
        ("patch recall", _fmt(summary["patch_recall"], pct=True)),
        ("precision", _fmt(summary["precision"], pct=True)),
        ("geolocation p95", _fmt(summary["geoloc_p95_m"], " m")),
        ("position RMSE", _fmt(summary["pos_rmse_m"], " m")),
        ("photos", _fmt(summary["photos"])),
        ("detected areas", _fmt(summary["patches"])),
        ("inspections", f"{summary['inspections']} ({summary['inspected_confirmed']} confirmed)"),
        ("wall time", _fmt(summary["wall_s"], " s")),
    ]
    kpi_html = "".join(
        f"<div class='kpi'>{html.escape(k)}<b>{html.escape(v)}</b></div>" for k, v in kpis
    )
    scenario_rows = [
        {"setting": "area", "value": outcome.area.source},
        {
            "setting": "vehicle",
            "value": s.connect
            or f"SITL instance {s.instance}, speedup {s.speedup:g}, world seed {s.world_seed}",
        },
        {
            "setting": "wind",
            "value": "n/a"
            if s.connect
            else f"{s.wind_mps:g} m/s from {s.wind_dir_deg:g}°, {s.turbulence} turbulence",
        },
        {"setting": "controller / estimator", "value": f"{s.controller} / EKF, {s.airframe}"},
        {
            "setting": "survey",
            "value": f"{s.alt_m:g} m AGL, {s.speed_mps:g} m/s, overlaps "
            f"{s.front_overlap_pct:g} % front / {s.side_overlap_pct:g} % side, "
            f"{outcome.survey.path.length_m:.0f} m path",
        },
        {
            "setting": "camera",
            "value": f"{s.camera.name}, GSD "
            f"{100 * s.camera.gsd_m(s.alt_m):.2f} cm at {s.alt_m:g} m",
        },
        {
            "setting": "inspection",
            "value": f"{s.inspection.alt_m:g} m AGL when a patch is seen "
            f"in {s.inspection.confirm_frames} frames at confidence ≥ "
            f"{s.inspection.confirm_confidence:g} (at most {s.inspection.max_inspections})",
        },
        {"setting": "detector", "value": str(outcome.detector_info or outcome.detector_error)},
        {
            "setting": "status",
            "value": f"{outcome.status}; vehicle time "
            f"{outcome.vehicle_time_s:.0f} s, wall time {outcome.wall_s:.0f} s",
        },
    ]
    det_rows = (
        [
            {
                "metric": "scored true patches (≥ 10 m², centroid in the area)",
                "value": det.get("scored_patches"),
            },
            {"metric": "recalled", "value": det.get("recalled")},
            {"metric": "patch recall", "value": _fmt(det.get("patch_recall"), pct=True)},
            {
                "metric": "precision (detected areas on a true patch)",
                "value": _fmt(det.get("precision"), pct=True),
            },
            {"metric": "detected areas on no patch", "value": det.get("false_areas")},
            {
                "metric": "geolocation error median / p95 / max (m), to the imaged part",
                "value": f"{_fmt(det.get('geoloc_median_m'))} / {_fmt(det.get('geoloc_p95_m'))} / "
                f"{_fmt(det.get('geoloc_max_m'))}",
            },
            {
                "metric": "geolocation error p95 (m), to the whole patch",
                "value": _fmt(det.get("geoloc_whole_p95_m")),
            },
        ]
        if det.get("available")
        else [{"metric": "ground truth", "value": det.get("reason")}]
    )
    flight_rows = (
        [
            {"metric": k, "value": flight.get(k)}
            for k in (
                "metrics_against",
                "scored_samples",
                "pos_rmse_m",
                "pos_max_m",
                "att_rmse_deg",
                "setpoints_logged",
                "max_setpoint_gap_ms",
                "within_one_period_pct",
                "deadline_misses",
            )
            if k in flight
        ]
        if flight.get("available")
        else [{"metric": "flight", "value": flight.get("reason")}]
    )
    if outcome.flight is not None:
        flight_rows.append(
            {
                "metric": "outcome",
                "value": f"{outcome.flight.outcome}: "
                f"{outcome.flight.reason}; landed {outcome.flight.landed}",
            }
        )
    files = "".join(
        f"<li><a href='{html.escape(Path(p).relative_to(outcome.out_dir).as_posix())}'>"
        f"{html.escape(Path(p).relative_to(outcome.out_dir).as_posix())}</a> ({html.escape(k)})"
        "</li>"
        for k, p in record["files"].items()
        if Path(p).is_relative_to(outcome.out_dir)
    )
    camera = "".join(f"<li>{html.escape(c)}</li>" for c in outcome.camera_problems)
    figs = _img(pngs[0], "survey map") if pngs else ""
    patch_rows = det.get("patches", [])
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>Locust survey report</title>
<style>{_CSS}</style></head><body>
<h1>Desert-locust survey report</h1>
<p class="small">{html.escape(outcome.area.source)} · home {outcome.home.lat_deg:.5f} N,
{outcome.home.lon_deg:.5f} E · flightstack survey</p>
{banner}{found}
<div>{kpi_html}</div>
<h2>Scenario</h2>{_table(scenario_rows)}
{"<h2>Camera problems</h2><ul>" + camera + "</ul>" if camera else ""}
<h2>Map</h2>{figs}
<h2>Detection against the ground truth</h2>{_table(det_rows)}
{_table(patch_rows) if patch_rows else ""}
<h2>Inspection passes (closing the loop)</h2>
{
        _table(record["inspections"])
        if record["inspections"]
        else "<p>No patch was confirmed for an inspection pass.</p>"
    }
<h2>Flight tracking (ASMC + EKF, OFFBOARD)</h2>{_table(flight_rows)}
<h2>Figures</h2>{"".join(_img(p, p.stem) for p in pngs[1:])}
<h2>Files</h2><ul>{files}</ul>
</body></html>
"""
