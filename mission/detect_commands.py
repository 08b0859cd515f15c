"""Locust-detection subcommands (``mission train``, ``classify``, ``detect``).

torch and the detector are imported by the handlers, not here (the errors and the weights'
names come from torch-free modules): every ``mission`` command
builds this parser, and ``mission upload`` need not wait the seconds torch takes to load.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from flightstack.camera import DEFAULT_CAMERA, Camera, CameraError, camera_by_name
from flightstack.geodetic import DEFAULT_HOME, Home
from flightstack.option_types import seed
from mission.errors import CnnError, DetectionError
from mission.weights_catalog import ARCHITECTURE_NAMES, DEFAULT_WEIGHTS, SYMMETRIES, WEIGHTS_DIR

#: Training data defaults of the shipped weights (seeds disjoint from the benchmark's).
TRAIN_SEED = 1


@dataclass(frozen=True)
class TrainRecipe:
    """How an architecture's shipped weights were trained (their .json records the rest):
    tiles, epochs, draws per epoch of a solitarious positive tile (its sampling weight; 3
    with a full-resolution first stage lost accuracy, docs/detection.md), and the extra
    tiles aimed at solitarious patches with their share of positives."""

    count: int
    epochs: int
    solitary_repeat: int = 1
    solitary_count: int = 0
    solitary_positive_fraction: float = 1.0


TRAIN_RECIPES = {
    "thesis_cnn": TrainRecipe(3000, 16),
    "locust_fcn": TrainRecipe(8000, 6),
    "locust_fcn_stem": TrainRecipe(8000, 6),
    "locust_fcn_count": TrainRecipe(8000, 6, solitary_count=6000, solitary_positive_fraction=0.25),
}


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add these subcommands to the ``mission`` parser."""
    p = subparsers.add_parser("train", help="train the locust CNN on rendered tiles")
    p.add_argument("--seed", type=seed, default=TRAIN_SEED, help="tile generator seed")
    p.add_argument("--count", type=int, help="tiles to render (3000 thesis_cnn, 8000 the FCNs)")
    p.add_argument("--architecture", default="thesis_cnn", choices=sorted(ARCHITECTURE_NAMES))
    p.add_argument("--epochs", type=int, help="16 thesis_cnn, 6 the FCNs")
    p.add_argument("--solitary-repeat", type=int, help="draws per epoch of a solitarious "
                   "positive tile (default 1)")  # fmt: skip
    p.add_argument("--solitary-count", type=int, help="more training tiles (training split "
                   "only) whose positives are aimed at solitarious patches, from worlds of "
                   "their own (render_tiles aim_phase; 6000 locust_fcn_count, else 0)")  # fmt: skip
    p.add_argument("--solitary-positive-fraction", type=float, help="share of positives "
                   "among those tiles (0.25 locust_fcn_count, else 1)")  # fmt: skip
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate")
    p.add_argument("--torch-seed", type=seed, default=0)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--camera", default=None, help="camera preset the tiles are rendered through "
                   f"(flightstack.camera.CAMERAS; default {DEFAULT_CAMERA.name!r})")  # fmt: skip
    p.add_argument("--out", type=Path, default=WEIGHTS_DIR, help="directory for weights")
    p.add_argument("--name", default=None, help="weights file stem (default: the architecture)")
    p.add_argument(
        "--overwrite", action="store_true", help="replace weights already at --out/NAME.pt"
    )
    p.add_argument(
        "--plots", type=Path, default=None, help="directory for the PNGs (default: --out)"
    )
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_train)

    p = subparsers.add_parser("classify", help="locust probability of image files")
    p.add_argument("images", nargs="+", type=Path, metavar="IMAGE")
    p.add_argument("--weights", type=Path, default=None, help=f"default: {DEFAULT_WEIGHTS}")
    p.add_argument("--threads", type=int, default=2)
    _add_symmetries(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_classify)

    p = subparsers.add_parser("detect", help="find and geolocate locusts in survey frames")
    p.add_argument("frames_dir", type=Path, metavar="FRAMES_DIR")
    p.add_argument("--out", type=Path, default=None, help="default: FRAMES_DIR/detections")
    p.add_argument("--weights", type=Path, default=None)
    p.add_argument(
        "--threshold",
        type=float,
        default=None,
        help="locust probability of a detection (default: the weights' own)",
    )
    p.add_argument(
        "--link-m", type=float, default=None, help="patch linking distance, m (the detector's)"
    )
    p.add_argument("--threads", type=int, default=2)
    _add_symmetries(p)
    p.add_argument(
        "--truth", type=Path, default=None, help="ground-truth GeoJSON to draw on the map"
    )
    p.add_argument("--no-map", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_detect)


def _add_symmetries(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--symmetries", type=int, choices=SYMMETRIES, default=1,
        help="classify each tile also turned and mirrored, this many ways in all, and average "
        "(test-time augmentation: fewer false positives at that many times the cost; default 1)",
    )  # fmt: skip


def _fail(command: str, message: str) -> int:
    print(f"mission {command}: error: {message}", file=sys.stderr)
    return 1


def _set_threads(threads: int) -> None:
    import torch

    torch.set_num_threads(max(1, threads))


def _train(args: argparse.Namespace) -> int:
    from mission.training import (
        TrainConfig,
        plot_confusion,
        plot_loss_curve,
        save_result,
        split_indices,
        train,
    )

    name = args.name or args.architecture
    recipe = TRAIN_RECIPES.get(args.architecture, TRAIN_RECIPES["thesis_cnn"])
    for option in fields(recipe):  # what the command line leaves out, the recipe says
        if getattr(args, option.name) is None:
            setattr(args, option.name, getattr(recipe, option.name))
    try:
        config = TrainConfig(architecture=args.architecture, epochs=args.epochs,
                             batch_size=args.batch_size, learning_rate=args.lr,
                             torch_seed=args.torch_seed, threads=args.threads,
                             solitary_repeat=args.solitary_repeat)  # fmt: skip
        if args.count < 10:
            raise CnnError(f"--count must be at least 10, got {args.count}")
        if args.solitary_count < 0:
            raise CnnError(f"--solitary-count must be >= 0, got {args.solitary_count}")
        if not 0.0 <= args.solitary_positive_fraction <= 1.0:
            raise CnnError("--solitary-positive-fraction must be in [0, 1], got "
                           f"{args.solitary_positive_fraction}")  # fmt: skip
        camera = DEFAULT_CAMERA if args.camera is None else camera_by_name(args.camera)
        weights = args.out / f"{name}.pt"
        if weights.exists() and not args.overwrite:
            # Checked before the minutes of training: the default --out holds the shipped
            # weights, which a quick experiment must not replace by accident.
            raise CnnError(
                f"{weights} exists; pass --overwrite to replace it, or --out DIR / --name STEM"
            )
        try:
            from sitl.world import render_tiles
        except ImportError as exc:
            raise CnnError(
                f"the tile generator (sitl.world.render_tiles) is missing: {exc}"
            ) from None
        started = time.perf_counter()
        print(f"rendering {args.count} tiles (seed {args.seed}, camera {camera.name}) ...",
              file=sys.stderr)  # fmt: skip
        tiles = render_tiles(args.seed, args.count, progress=not args.no_progress, camera=camera)
        extra = None
        if args.solitary_count:
            print(f"rendering {args.solitary_count} more training tiles aimed at solitarious "
                  "patches ...", file=sys.stderr)  # fmt: skip
            more = render_tiles(args.seed, args.solitary_count, camera=camera,
                                positive_fraction=args.solitary_positive_fraction,
                                aim_phase="solitary",
                                progress=not args.no_progress)  # fmt: skip
            extra = (more.images, more.labels, more.insect_map)
        render_s = time.perf_counter() - started
        solitary = (tiles.labels == 1) & (tiles.phase == "solitary")
        repeat = args.solitary_repeat
        repeats = np.where(solitary, repeat, 1) if repeat > 1 else None
        result = train(tiles.images, tiles.labels, config, progress=not args.no_progress,
                       insect_maps=tiles.insect_map, repeats=repeats, extra=extra,
                       on_epoch=lambda r: print(
                           f"epoch {r.epoch}: train loss {r.train_loss:.4f}, val loss "
                           f"{r.val_loss:.4f}, val accuracy {100 * r.val_accuracy:.2f} %",
                           file=sys.stderr))  # fmt: skip
        _, val_idx = split_indices(len(tiles.images), config.validation_fraction,
                                   config.split_seed)  # fmt: skip
        data = {"generator": "sitl.world.render_tiles", "seed": args.seed,
                "count": args.count, "tile_px": 128,
                "positive_fraction": float(np.mean(tiles.labels))}  # fmt: skip
        if camera != DEFAULT_CAMERA:  # the shipped weights' metadata stay as they were
            data["camera"] = camera.name
        if extra is not None:  # likewise recorded only when given
            data["solitary_tiles"] = {
                "generator": "sitl.world.render_tiles", "seed": args.seed,
                "aim_phase": "solitary", "count": args.solitary_count,
                "positive_fraction_asked": args.solitary_positive_fraction,
                "positive_fraction": float(np.mean(extra[1])),
                "split": "training only"}  # fmt: skip
        meta = save_result(result, weights, config, data, tiles.images[val_idx])
        plots = args.plots or args.out
        plots.mkdir(parents=True, exist_ok=True)
        plot_loss_curve(result.history, plots / f"{name}_loss.png")
        plot_confusion(result.confusion, plots / f"{name}_confusion.png")
    except (CnnError, CameraError, OSError) as exc:
        return _fail("train", str(exc))
    metrics = result.metrics()
    summary = {
        "weights": str(weights),
        "architecture": meta.architecture,
        "storage_dtype": meta.storage_dtype,
        "train_tiles": int(len(tiles.images) - len(val_idx) + args.solitary_count),
        "val_tiles": int(len(val_idx)),
        "val_accuracy": metrics["accuracy"],
        "val_fp_rate": metrics["fp_rate"],
        "val_fn_rate": metrics["fn_rate"],
        "render_s": round(render_s, 2),
        "total_s": round(time.perf_counter() - started, 2),
    }
    print(f"weights: {weights} ({meta.storage_dtype}); validation accuracy "
          f"{100 * metrics['accuracy']:.2f} %, false positives {100 * metrics['fp_rate']:.2f} %, "
          f"{summary['total_s']} s")  # fmt: skip
    print(f"plots: {plots / (name + '_loss.png')}, {plots / (name + '_confusion.png')}")
    if args.json:
        print(json.dumps(summary))
    return 0


def _classify(args: argparse.Namespace) -> int:
    from mission.classifier import Classifier, load_image

    _set_threads(args.threads)
    try:
        classifier = Classifier.load(args.weights)
    except CnnError as exc:
        return _fail("classify", str(exc))
    classifier.symmetries = args.symmetries
    failed = 0
    for path in args.images:
        try:
            prob = float(classifier.predict_images([load_image(path)])[0])
        except CnnError as exc:
            print(f"mission classify: error: {exc}", file=sys.stderr)
            failed += 1
            continue
        if args.json:
            print(json.dumps({"path": str(path), "locust_prob": round(prob, 6)}))
        else:
            verdict = "locust" if prob >= classifier.metadata.decision_threshold else "no locust"
            print(f"{path}: {verdict} (p = {prob:.4f})")
    return 1 if failed else 0


def _camera_from_record(record: Any) -> Camera:
    model = getattr(record, "camera_model", None)
    if callable(model):
        try:
            camera = model()
        except ValueError as exc:
            raise DetectionError(str(exc)) from None
        if isinstance(camera, Camera):
            return camera
    return DEFAULT_CAMERA


def _detect(args: argparse.Namespace) -> int:
    from mission.classifier import Classifier
    from mission.detection import (
        DEFAULT_LINK_M,
        FrameDetector,
        OnlineDetector,
        split_detections,
    )
    from mission.detections_io import DetectionLog, write_products

    _set_threads(args.threads)
    frames_dir: Path = args.frames_dir
    out_dir: Path = args.out or frames_dir / "detections"
    try:
        if not frames_dir.is_dir():  # before read_captures: a clearer message
            raise DetectionError(f"{frames_dir}: no such frames directory")
        try:
            from sitl.world import read_captures
        except ImportError as exc:
            raise DetectionError(
                f"capture reader (sitl.world.read_captures) missing: {exc}"
            ) from None
        try:
            records = read_captures(frames_dir)
        except (ValueError, OSError) as exc:
            raise DetectionError(str(exc)) from None
        classifier = Classifier.load(args.weights)
        classifier.symmetries = args.symmetries
        home = _home_of(records)
        camera = _camera_from_record(records[0]) if records else DEFAULT_CAMERA
        detector = FrameDetector(classifier, camera, home, threshold=args.threshold)
        truth = _truth_polygons(args.truth, home) if args.truth else []
    except (CnnError, CameraError, OSError) as exc:
        return _fail("detect", str(exc))
    started = time.perf_counter()
    with DetectionLog(out_dir) as log:
        online = OnlineDetector(detector, frames_dir, log)
        for record in records:
            online.add_frame(record)
            if online.failures and online.failures[-1][0] == record.image_index:
                print(f"mission detect: frame {record.image_index} failed: "
                      f"{online.failures[-1][2]}", file=sys.stderr)  # fmt: skip
    patches, points = split_detections(
        online.detections, DEFAULT_LINK_M if args.link_m is None else args.link_m
    )
    try:
        paths = write_products(out_dir, online.results, patches, home, truth, not args.no_map)
    except OSError as exc:
        return _fail("detect", f"writing products in {out_dir}: {exc}")
    tiles_per_s = online.tiles / online.classify_seconds if online.classify_seconds else 0.0
    summary = {
        "frames": len(online.results),
        "failed_frames": len(online.failures),
        "tiles": online.tiles,
        "detections": len(online.detections),
        "patches": len(patches),
        "point_detections": len(points),
        "infested_area_m2": round(sum(p.area_m2 for p in patches), 2),
        "tiles_per_s": round(tiles_per_s, 1),
        "wall_s": round(time.perf_counter() - started, 2),
        "outputs": {k: str(v) for k, v in paths.items()} | {"log": str(log.path)},
    }
    print(f"{summary['frames']} frames ({summary['failed_frames']} failed), {online.tiles} tiles "
          f"at {tiles_per_s:.0f} tiles/s: {summary['detections']} positive tiles, "
          f"{len(patches)} infested areas, {summary['infested_area_m2']} m², "
          f"{len(points)} point detections (lone tiles, not patches)")  # fmt: skip
    for p in patches:
        n, e = p.centroid_ne_m
        print(f"  patch {p.patch_id}: N {n:.1f} m E {e:.1f} m, {p.area_m2:.1f} m², "
              f"~{p.density_per_m2:.0f}/m², frames {p.frames}")  # fmt: skip
    print(f"outputs in {out_dir}")
    if args.json:
        print(json.dumps(summary))
    return 1 if online.failures else 0


def _home_of(records: list[Any]) -> Home:
    home = getattr(records[0], "home", None) if records else None
    if isinstance(home, dict):
        try:
            return Home(float(home["lat_deg"]), float(home["lon_deg"]), float(home["alt_m"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise DetectionError(f"capture record home {home!r} is unusable ({exc})") from None
    return home if isinstance(home, Home) else DEFAULT_HOME


def _truth_polygons(path: Path, home: Home) -> list[np.ndarray]:
    try:
        from sitl.world import read_ground_truth
    except ImportError as exc:
        raise DetectionError(f"ground-truth reader missing: {exc}") from None
    try:
        return [np.asarray(p.polygon_ne_m) for p in read_ground_truth(path, home)]
    except ValueError as exc:
        raise DetectionError(str(exc)) from None
