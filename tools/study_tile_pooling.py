"""How a fully convolutional network's tile score pools its score map: log-sum-exp (as the
FCNs train) against the highest cell and the mean of the k highest, each at a threshold chosen
on calibration tiles and then applied once to the benchmark's held-out tiles.

    python tools/study_tile_pooling.py [--weights PT] [--calibration-seed 2] [--tiles 2000]
                                       [--fp-max 0.006]

The threshold of each pool is the one with the best calibration accuracy whose false-positive
rate is at most ``--fp-max`` on the raw tiles and on them as the camera's JPEGs. The held-out
tiles are ``tools/bench_detect.py``'s (seed 9001). The last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mission.classifier import Classifier, tiles_to_tensor
from mission.cnn import LocustFCN
from mission.errors import WeightsError
from mission.training import jpeg_round_trip
from sitl.world.capture import JPEG_QUALITY
from sitl.world.tiles import render_tiles

HELD_OUT_SEED = 9001  # tools/bench_detect.py's TILE_SEED
TOP_K = (1, 2, 3, 4, 6)


def score_maps(classifier: Classifier, images: np.ndarray) -> np.ndarray:
    """The network's score-map cells (N, cells) of uint8 tiles."""
    meta, model = classifier.metadata, classifier.model
    out = []
    with torch.inference_mode():
        for start in range(0, len(images), 64):
            x = tiles_to_tensor(images[start : start + 64], meta.mean_rgb, meta.std_rgb)
            x = x.contiguous(memory_format=torch.channels_last)
            out.append(model.score_map(x).float().flatten(1).numpy())
    return np.concatenate(out)


def pooled(cells: np.ndarray) -> dict[str, np.ndarray]:
    """Each pool's tile score of score-map cells (N, cells)."""
    lse = LocustFCN.pool(torch.from_numpy(cells))[:, 1].double().numpy()  # as the FCNs train
    ranked = -np.sort(-cells, axis=1)
    return {"lse": lse, **{f"top{k}": ranked[:, :k].mean(1) for k in TOP_K}}


def choose(raw: np.ndarray, jpeg: np.ndarray, y: np.ndarray, fp_max: float) -> float:
    """The threshold of best accuracy on ``raw`` with both false-positive rates ≤ ``fp_max``."""
    best_t, best_acc = math.inf, -1.0
    for t in np.unique(np.concatenate([raw, jpeg])):
        if (raw[~y] >= t).mean() <= fp_max and (jpeg[~y] >= t).mean() <= fp_max:
            acc = float(((raw >= t) == y).mean())
            if acc > best_acc:
                best_t, best_acc = float(t), acc
    return best_t


def _share(found: np.ndarray) -> float | None:
    """The share of True in ``found``; None for none at all (no such tiles)."""
    return float(found.mean()) if found.size else None


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--weights", type=Path, default=None)
    parser.add_argument("--calibration-seed", type=int, default=2)
    parser.add_argument("--tiles", type=int, default=2000)
    parser.add_argument("--fp-max", type=float, default=0.006)
    args = parser.parse_args(argv)
    if args.tiles < 100:
        parser.error(f"--tiles must be at least 100, got {args.tiles}")
    if not 0.0 < args.fp_max < 1.0:
        parser.error(f"--fp-max must be in (0, 1), got {args.fp_max}")
    try:
        classifier = Classifier.load(args.weights)
    except WeightsError as exc:
        raise SystemExit(f"--weights: {exc}") from None
    if not hasattr(classifier.model, "score_map"):
        raise SystemExit(f"{classifier.source}: the network has no score map to pool")
    scores: dict[str, dict[str, np.ndarray]] = {}
    sets: dict[str, Any] = {}
    for name, seed in (("calibration", args.calibration_seed), ("held_out", HELD_OUT_SEED)):
        tiles = render_tiles(seed, args.tiles)
        quality, rng = (JPEG_QUALITY, JPEG_QUALITY), np.random.default_rng(0)
        jpeg = jpeg_round_trip(tiles.images, 1.0, rng, quality, full_chroma=True)
        sets[name] = tiles
        scores[name] = {"raw": score_maps(classifier, tiles.images),
                        "jpeg": score_maps(classifier, jpeg)}  # fmt: skip
    cal, test = sets["calibration"], sets["held_out"]
    yc, yt = cal.labels.astype(bool), test.labels.astype(bool)
    solitary = yt & (test.phase == "solitary")
    results = {}
    cal_pools = {k: pooled(v) for k, v in scores["calibration"].items()}
    test_pools = {k: pooled(v) for k, v in scores["held_out"].items()}
    for pool in cal_pools["raw"]:
        t = choose(cal_pools["raw"][pool], cal_pools["jpeg"][pool], yc, args.fp_max)
        raw, jpeg = test_pools["raw"][pool] >= t, test_pools["jpeg"][pool] >= t
        results[pool] = {
            "threshold_logit": round(t, 3),
            "tile_accuracy": float((raw == yt).mean()),
            "tile_accuracy_jpeg": float((jpeg == yt).mean()),
            "fp_rate": float(raw[~yt].mean()),
            "fp_rate_jpeg": float(jpeg[~yt].mean()),
            "solitary_adult_recall": _share(raw[solitary & (test.stage == "adult")]),
            "solitary_hopper_recall": _share(raw[solitary & (test.stage == "hopper")]),
        }
        r = results[pool]
        print(f"{pool:5s} threshold {t:+.3f}: tile accuracy {r['tile_accuracy']:.2%} raw, "
              f"{r['tile_accuracy_jpeg']:.2%} JPEG; false positives {r['fp_rate']:.2%} / "
              f"{r['fp_rate_jpeg']:.2%}")  # fmt: skip
    print(json.dumps({"weights": classifier.source, "fp_max": args.fp_max, "pools": results}))


if __name__ == "__main__":
    main()
