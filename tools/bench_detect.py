"""Locust detection benchmark: tile accuracy, throughput, geolocation and patch recall.

Everything is rendered by the SITL world from seeds disjoint from the training data
(``mission train`` uses tile seed 1; this tool uses tile seed 9001 and world seeds 9100+):

1. Tile accuracy and false-positive rates on held-out labelled tiles (``render_tiles``).
2. Throughput of the classifier on 2 CPU threads (uint8 tiles in, probabilities out:
   normalisation, batching and the network included).
3. A simulated survey per world: lawn-mower transects at 30 m above ground, 20 % front and
   side overlap; frames rendered at the TRUE pose (small attitude wander as a multicopter
   holding a line in wind), written as the SITL camera writes them (JPEG + EXIF +
   captures.jsonl), then detected with the ESTIMATED pose: the truth plus EKF-like errors
   (attitude σ 0.4° roll/pitch, 0.5° yaw; position σ 3 cm horizontal, 5 cm vertical).
   Patches are merged with support (``merge_detections``: at least two positive tiles);
   lone tiles are point detections and not counted as areas. Patch recall: the share of
   true *infested* patches (bands and swarms, i.e. gregarious, of 10 m² or more) that a
   detected patch overlaps (within 1 m); solitarious patches are listed, not scored.
   Geolocation error of a recalled patch, as the survey report scores it (docs/survey.md):
   distance from the centroid of the detected patches overlapping it to the centroid of
   the part of the true patch the frames imaged; the distance to the whole patch's
   centroid and to the true polygon (0 inside) are the other figures. False areas:
   detected patches that touch no true patch (of any kind).

    python tools/bench_detect.py [--tiles N] [--worlds N] [--side-m M] [--weights PT]
                                 [--camera NAME] [--symmetries 1|2|4|8]

``--camera`` renders the held-out tiles and the survey frames through another preset of
``flightstack.camera.CAMERAS`` (default the SITL's); ``--worlds 0`` scores the tiles only;
``--symmetries`` averages every score (tiles, throughput and surveys) over that many of a
tile's turns and mirror images (``mission detect --symmetries``).

The last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import shapely
import torch

from flightstack.camera import DEFAULT_CAMERA, Camera, ground_points_ned
from flightstack.frames import quat_from_euler, quat_multiply
from flightstack.geodetic import ned_to_geodetic
from flightstack.option_types import camera_option
from mission.classifier import Classifier
from mission.detection import (
    FrameDetector,
    OnlineDetector,
    Patch,
    split_detections,
)
from mission.detections_io import DetectionLog, write_products
from mission.training import jpeg_round_trip
from mission.weights_catalog import SYMMETRIES
from sitl.world import CaptureRecord, World, generate_world, read_captures, render_frame
from sitl.world.capture import JPEG_QUALITY, camera_dict, write_capture
from sitl.world.tiles import render_tiles

TILE_SEED = 9001
WORLD_SEED = 9100
ALTITUDE_M = 30.0
OVERLAP = 0.2
SPEED_MPS = 5.0
ATT_SIGMA_RAD = (math.radians(0.4), math.radians(0.4), math.radians(0.5))
POS_SIGMA_M = (0.03, 0.03, 0.05)
MIN_PATCH_M2 = 10.0


def bench_tiles(
    classifier: Classifier, count: int, camera: Camera = DEFAULT_CAMERA
) -> dict[str, Any]:
    t0 = time.perf_counter()
    tiles = render_tiles(TILE_SEED, count, camera=camera)
    render_s = time.perf_counter() - t0
    probs = classifier.predict_tiles(tiles.images)
    threshold = classifier.metadata.decision_threshold
    pred = probs >= threshold
    y = tiles.labels.astype(bool)
    gregarious = ~y | (tiles.phase == "gregarious")
    out: dict[str, Any] = {
        "tiles": len(y),
        "positives": int(y.sum()),
        "camera": camera.name,
        "threshold": threshold,
        "tile_accuracy": float(np.mean(pred == y)),
        "tile_accuracy_at_0.5": float(np.mean((probs >= 0.5) == y)),
        "tile_accuracy_gregarious": float(np.mean(pred[gregarious] == y[gregarious])),
        "fp_rate": float(np.mean(pred[~y])),
        "fn_rate": float(np.mean(~pred[y])),
        "render_s": round(render_s, 1),
    }
    desert = ~y & (tiles.negative_kind == "desert")
    out["fp_rate_plain_desert"] = float(np.mean(pred[desert])) if desert.any() else None
    # The same tiles as the survey camera stores them (JPEG quality 92, 4:4:4), and at
    # 4:2:0 (OpenCV's default, which this figure used before 2026-12-13).
    quality = (JPEG_QUALITY, JPEG_QUALITY)
    jpeg = jpeg_round_trip(tiles.images, 1.0, np.random.default_rng(0), quality, full_chroma=True)
    jpeg420 = jpeg_round_trip(tiles.images, 1.0, np.random.default_rng(0), quality)
    pred_420 = classifier.predict_tiles(jpeg420) >= threshold
    out["tile_accuracy_jpeg420"] = float(np.mean(pred_420 == y))
    out["fp_rate_jpeg420"] = float(np.mean(pred_420[~y]))
    pred_jpeg = classifier.predict_tiles(jpeg) >= threshold
    out["tile_accuracy_jpeg"] = float(np.mean(pred_jpeg == y))
    out["fp_rate_jpeg"] = float(np.mean(pred_jpeg[~y]))
    by_kind = {}
    for kind in sorted(set(tiles.negative_kind[~y])):
        m = ~y & (tiles.negative_kind == kind)
        by_kind[kind] = {"n": int(m.sum()), "fp_rate": round(float(np.mean(pred[m])), 4)}
    out["fp_by_negative_kind"] = by_kind
    recall = {}
    for stage in ("hopper", "adult"):
        for phase in ("solitary", "gregarious"):
            m = y & (tiles.stage == stage) & (tiles.phase == phase)
            if m.any():
                recall[f"{phase}_{stage}"] = {
                    "n": int(m.sum()),
                    "recall": round(float(np.mean(pred[m])), 4),
                }
    for lo, hi, name in ((1, 1, "1_insect"), (2, 5, "2-5_insects"), (6, 10**9, "6+_insects")):
        m = y & (tiles.insects >= lo) & (tiles.insects <= hi)
        if m.any():
            recall[name] = {"n": int(m.sum()), "recall": round(float(np.mean(pred[m])), 4)}
    out["recall_by_kind"] = recall
    return out


def bench_throughput(classifier: Classifier, threads: int, workers: int, seconds: float) -> float:
    """Best of repeated runs over 768 tiles (uint8 in, probabilities out), tiles/s."""
    torch.set_num_threads(threads)
    tiles = np.random.default_rng(0).integers(0, 256, (768, 128, 128, 3), dtype=np.uint8)
    classifier.predict_tiles(tiles[:64], workers=workers)
    best = 0.0
    deadline = time.perf_counter() + seconds
    while time.perf_counter() < deadline:
        t0 = time.perf_counter()
        classifier.predict_tiles(tiles, workers=workers)
        best = max(best, len(tiles) / (time.perf_counter() - t0))
    return best


def survey_poses(world: World, camera: Camera, rng: np.random.Generator) -> list[dict[str, Any]]:
    """True and estimated poses of the frames of a north-south lawn-mower survey."""
    across_m, along_m = camera.footprint_m(ALTITUDE_M)
    spacing = across_m * (1 - OVERLAP)
    trigger = along_m * (1 - OVERLAP)
    n_min, e_min = world.area_ne_m.min(axis=0)
    n_max, e_max = world.area_ne_m.max(axis=0)
    lines = np.arange(e_min + spacing / 2, e_max - spacing / 2 + spacing, spacing)
    poses = []
    t = 0.0
    for k, east in enumerate(lines):
        stations = np.arange(n_min + trigger / 2, n_max - trigger / 2 + trigger, trigger)
        heading = 0.0 if k % 2 == 0 else math.pi
        if k % 2:
            stations = stations[::-1]
        for north in stations:
            true_pos = np.array(
                [north, east + rng.normal(0, 0.3), -ALTITUDE_M + rng.normal(0, 0.2)]
            )
            roll, pitch = rng.normal(0, math.radians(2.0), 2)
            yaw = heading + rng.normal(0, math.radians(2.0))
            q_true = quat_from_euler(roll, pitch, yaw)
            err = quat_from_euler(*(rng.normal(0, s) for s in ATT_SIGMA_RAD))
            q_est = quat_multiply(q_true, err)
            est_pos = true_pos + rng.normal(0, POS_SIGMA_M)
            poses.append(
                {
                    "time_s": t,
                    "true_pos": true_pos,
                    "q_true": q_true,
                    "est_pos": est_pos,
                    "q_est": q_est / np.linalg.norm(q_est),
                }
            )
            t += trigger / SPEED_MPS
        t += spacing / SPEED_MPS
    return poses


def fly_survey(world: World, camera: Camera, frames_dir: Path, seed: int) -> int:
    rng = np.random.default_rng([seed, 0xBE7C])
    poses = survey_poses(world, camera, rng)
    home = {"lat_deg": world.home.lat_deg, "lon_deg": world.home.lon_deg, "alt_m": world.home.alt_m}
    for i, p in enumerate(poses):
        img = render_frame(world, camera, p["true_pos"], p["q_true"], rng)
        lat, lon, alt = ned_to_geodetic(p["est_pos"], world.home)
        record = CaptureRecord(
            image_index=i,
            time_usec=int(p["time_s"] * 1e6),
            file_name=f"frame_{i:05d}.jpg",
            lat_deg=lat,
            lon_deg=lon,
            alt_msl_m=alt,
            relative_alt_m=-float(p["est_pos"][2]),
            position_ned_m=tuple(float(v) for v in p["est_pos"]),  # type: ignore[arg-type]
            q_frd_to_ned=tuple(float(v) for v in p["q_est"]),  # type: ignore[arg-type]
            truth_position_ned_m=tuple(float(v) for v in p["true_pos"]),  # type: ignore[arg-type]
            truth_q_frd_to_ned=tuple(float(v) for v in p["q_true"]),  # type: ignore[arg-type]
            camera=camera_dict(camera),
            time_utc_usec=1_767_225_600_000_000 + int(p["time_s"] * 1e6),
            home=home,
        )
        write_capture(frames_dir, record, img)
    return len(poses)


def projection_errors(online: OnlineDetector, records: list[CaptureRecord]) -> list[float]:
    """Ground distance (m) between each positive tile's centre projected with the estimated
    pose and with the true pose: the geolocation chain's own error, detection aside."""
    truth = {r.image_index: r for r in records}
    camera = online.detector.camera
    out: list[float] = []
    for result in online.results:
        if not result.detections:
            continue
        rec = truth[result.pose.image_index]
        uv = np.array([[d.bbox_px[0] + 63.5, d.bbox_px[1] + 63.5] for d in result.detections])
        est = np.array([d.ground_ne_m for d in result.detections])
        true = ground_points_ned(
            camera, np.array(rec.truth_position_ned_m), np.array(rec.truth_q_frd_to_ned), uv
        )[:, :2]
        out += np.hypot(*(est - true).T).tolist()
    return out


def is_target(truth: Any) -> bool:
    """An infested patch the targets are about: a band or a swarm of 10 m² or more."""
    return bool(truth.phase == "gregarious" and truth.area_m2 >= MIN_PATCH_M2)


def score_survey(
    world: World, patches: list[Patch], footprints: list[shapely.Polygon]
) -> dict[str, Any]:
    imaged = shapely.union_all(footprints)
    detected = [p.polygon_ne_m for p in patches]
    tree = shapely.STRtree(detected) if detected else None
    recalled, errors, centroid_errors, polygon_errors, rows = 0, [], [], [], []
    gregarious_errors: list[float] = []
    big = [p for p in world.patches if is_target(p)]
    hit_any = np.zeros(len(detected), dtype=bool)
    for truth in world.patches:
        shape = shapely.Polygon(truth.polygon_ne_m)
        hits = tree.query(shape.buffer(1.0), predicate="intersects") if tree else []
        hit_any[np.asarray(hits, dtype=int)] = True
        if truth.area_m2 < MIN_PATCH_M2:
            continue
        target = is_target(truth)
        row = {
            "patch_id": truth.patch_id,
            "kind": f"{truth.phase} {truth.stage}",
            "area_m2": round(truth.area_m2, 1),
            "density_per_m2": round(truth.density_per_m2, 2),
            "scored": target,
            "detected": bool(len(hits)),
        }
        if len(hits):
            union = shapely.union_all([detected[int(h)] for h in hits])
            c = union.centroid
            to_polygon = float(shape.distance(c))
            c2c = math.hypot(c.x - truth.centroid_ne_m[0], c.y - truth.centroid_ne_m[1])
            seen = shape.intersection(imaged)
            err = float(c.distance(seen.centroid)) if seen.area > 0.0 else c2c
            if target:
                recalled += 1
                errors.append(err)
                centroid_errors.append(c2c)
                polygon_errors.append(to_polygon)
                gregarious_errors.append(err)
            row["imaged_pct"] = round(100.0 * seen.area / shape.area, 1)
            row["geoloc_err_m"] = round(err, 3)
            row["centroid_err_m"] = round(c2c, 3)
            row["to_polygon_err_m"] = round(to_polygon, 3)
            row["detected_area_m2"] = round(union.area, 1)
            row["estimated_density_per_m2"] = round(
                float(np.mean([patches[int(h)].density_per_m2 for h in hits])), 2
            )
        rows.append(row)
    return {
        "true_patches_10m2": len(big),
        "recalled": recalled,
        "geoloc_errors_m": errors,
        "centroid_errors_m": centroid_errors,
        "polygon_errors_m": polygon_errors,
        "gregarious_errors_m": gregarious_errors,
        "false_areas": int(np.count_nonzero(~hit_any)),
        "detected_areas": len(detected),
        "patches": rows,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tiles", type=int, default=2000, help="held-out tiles to score")
    parser.add_argument("--worlds", type=int, default=2, help="surveyed worlds")
    parser.add_argument("--side-m", type=float, default=110.0, help="side of a square world")
    parser.add_argument("--patches", type=int, default=10, help="patches per world")
    parser.add_argument("--weights", type=Path, default=None)
    parser.add_argument("--out", type=Path, default=None, help="keep frames and products here")
    parser.add_argument(
        "--camera",
        type=camera_option,
        default=DEFAULT_CAMERA,
        help=f"tiles' and frames' camera (default {DEFAULT_CAMERA.name!r})",
    )
    parser.add_argument(
        "--symmetries", type=int, choices=SYMMETRIES, default=1,
        help="average each tile's scores over this many of its turns and mirror images",
    )  # fmt: skip
    args = parser.parse_args(argv)
    classifier = Classifier.load(args.weights)
    classifier.symmetries = args.symmetries
    print(f"weights: {classifier.source} ({classifier.metadata.architecture}), "
          f"{args.symmetries} symmetries")  # fmt: skip

    camera: Camera = args.camera
    tiles = bench_tiles(classifier, args.tiles, camera)
    print(
        f"tiles: {tiles['tiles']} held-out ({tiles['positives']} positive; camera "
        f"{camera.name}), accuracy {100 * tiles['tile_accuracy']:.2f} %, "
        f"false positives {100 * tiles['fp_rate']:.2f} % (plain desert "
        f"{100 * (tiles['fp_rate_plain_desert'] or 0):.2f} %), "
        f"misses {100 * tiles['fn_rate']:.2f} %"
    )
    print(
        f"  threshold {tiles['threshold']}; accuracy at 0.5: "
        f"{100 * tiles['tile_accuracy_at_0.5']:.2f} %; without solitarious positives: "
        f"{100 * tiles['tile_accuracy_gregarious']:.2f} %"
    )
    print(
        f"  as JPEG {JPEG_QUALITY} 4:4:4 (what the camera stores): accuracy "
        f"{100 * tiles['tile_accuracy_jpeg']:.2f} %, "
        f"false positives {100 * tiles['fp_rate_jpeg']:.2f} %; at 4:2:0: "
        f"{100 * tiles['tile_accuracy_jpeg420']:.2f} %, {100 * tiles['fp_rate_jpeg420']:.2f} %"
    )
    print(f"  recall by kind: {json.dumps(tiles['recall_by_kind'])}")
    print(f"  false positives by negative: {json.dumps(tiles['fp_by_negative_kind'])}")
    speeds = {
        (threads, workers): bench_throughput(classifier, threads, workers, 4.0)
        for threads, workers in ((2, 1), (1, 2), (1, 1))
    }
    for (threads, workers), speed in speeds.items():
        print(f"throughput: {speed:.0f} tiles/s (torch threads {threads}, workers {workers})")
    (threads, workers), tps = max(speeds.items(), key=lambda kv: kv[1])
    torch.set_num_threads(threads)
    classifier.workers = workers
    print(f"  using torch threads {threads}, workers {workers} (2 cores at most)")

    side = args.side_m
    area = np.array([[0.0, 0.0], [side, 0.0], [side, side], [0.0, side]])
    total_big, total_recalled, errors, false_areas, frames, survey_tps = 0, 0, [], 0, 0, []
    centroid_errors: list[float] = []
    polygon_errors: list[float] = []
    detected_areas, points = 0, 0
    gregarious: list[float] = []
    projection: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        base = args.out or Path(tmp)
        for w in range(args.worlds):
            world = generate_world(WORLD_SEED + w, area, patch_count=args.patches)
            frames_dir = base / f"world_{w}"
            t0 = time.perf_counter()
            n = fly_survey(world, camera, frames_dir, WORLD_SEED + w)
            render_s = time.perf_counter() - t0
            detector = FrameDetector(classifier, camera, world.home)
            out_dir = frames_dir / "detections"
            records = read_captures(frames_dir)
            with DetectionLog(out_dir) as log:
                online = OnlineDetector(detector, frames_dir, log)
                for record in records:
                    online.add_frame(record)
            projection += projection_errors(online, records)
            patches, lone = split_detections(online.detections)
            write_products(out_dir, online.results, patches, world.home,
                           [p.polygon_ne_m for p in world.patches])  # fmt: skip
            score = score_survey(
                world, patches, [shapely.Polygon(r.footprint_ne_m) for r in online.results]
            )
            tps_w = online.tiles / online.classify_seconds
            survey_tps.append(tps_w)
            frames += n
            total_big += score["true_patches_10m2"]
            total_recalled += score["recalled"]
            errors += score["geoloc_errors_m"]
            centroid_errors += score["centroid_errors_m"]
            polygon_errors += score["polygon_errors_m"]
            detected_areas += score["detected_areas"]
            points += len(lone)
            gregarious += score["gregarious_errors_m"]
            false_areas += score["false_areas"]
            print(
                f"world {WORLD_SEED + w}: {n} frames (render {render_s:.0f} s), "
                f"{len(online.detections)} positive tiles, {len(patches)} patches "
                f"(+{len(lone)} point detections), {score['recalled']}/"
                f"{score['true_patches_10m2']} bands/swarms ≥10 m² found, "
                f"{score['false_areas']} areas on no patch, detect {tps_w:.0f} tiles/s"
            )
            for row in score["patches"]:
                print(f"  {json.dumps(row)}")
    recall = total_recalled / total_big if total_big else float("nan")
    p95 = float(np.percentile(errors, 95)) if errors else float("nan")
    c2c_p95 = float(np.percentile(centroid_errors, 95)) if centroid_errors else float("nan")
    poly_p95 = float(np.percentile(polygon_errors, 95)) if polygon_errors else float("nan")
    precision = 1 - false_areas / detected_areas if detected_areas else float("nan")
    print(
        f"survey: patch recall {100 * recall:.1f} % ({total_recalled}/{total_big}), "
        f"geolocation error p95 {p95:.2f} m, median "
        f"{np.median(errors) if errors else math.nan:.2f} m, to the imaged part (to the "
        f"whole patch's centroid p95 {c2c_p95:.2f} m, to its polygon {poly_p95:.2f} m); "
        f"{detected_areas} patches, {false_areas} on no patch (precision "
        f"{100 * precision:.1f} %), {points} point detections"
    )
    if projection:
        print(
            f"projection error of positive tiles (estimated vs true pose): p95 "
            f"{np.percentile(projection, 95):.3f} m over {len(projection)} tiles"
        )
    summary = {
        "architecture": classifier.metadata.architecture,
        "symmetries": classifier.symmetries,
        "tile_accuracy": round(tiles["tile_accuracy"], 4),
        "tile_accuracy_gregarious": round(tiles["tile_accuracy_gregarious"], 4),
        "threshold": tiles["threshold"],
        "fp_rate": round(tiles["fp_rate"], 4),
        "tile_accuracy_jpeg": round(tiles["tile_accuracy_jpeg"], 4),
        "fp_rate_jpeg": round(tiles["fp_rate_jpeg"], 4),
        "tile_accuracy_jpeg420": round(tiles["tile_accuracy_jpeg420"], 4),
        "fp_rate_jpeg420": round(tiles["fp_rate_jpeg420"], 4),
        "fp_rate_plain_desert": tiles["fp_rate_plain_desert"],
        "fn_rate": round(tiles["fn_rate"], 4),
        "recall_by_kind": {k: v["recall"] for k, v in tiles["recall_by_kind"].items()},
        "tiles_per_s": round(tps, 1),
        "tiles_per_s_by_threads_workers": {f"{t}x{w}": round(v, 1) for (t, w), v in speeds.items()},
        "detect_tiles_per_s": round(float(np.mean(survey_tps)), 1) if survey_tps else None,
        "geoloc_p95_m": round(p95, 3),
        "geoloc_median_m": round(float(np.median(errors)), 3) if errors else None,
        "centroid_err_p95_m": round(c2c_p95, 3),
        "geoloc_to_polygon_p95_m": round(poly_p95, 3),
        "precision": round(precision, 4),
        "detected_patches": detected_areas,
        "point_detections": points,
        "geoloc_p95_gregarious_m": round(float(np.percentile(gregarious, 95)), 3)
        if gregarious
        else None,
        "projection_err_p95_m": round(float(np.percentile(projection, 95)), 3)
        if projection
        else None,
        "patch_recall": round(recall, 4),
        "patches_10m2": total_big,
        "false_areas": false_areas,
        "frames": frames,
        "held_out_tiles": tiles["tiles"],
        "held_out_positives": tiles["positives"],
        "held_out_by_kind": {k: v["n"] for k, v in tiles["recall_by_kind"].items()},
        "camera": camera.name,
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
