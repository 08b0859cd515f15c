"""Benchmark the survey-world renderer: one full camera frame, and labelled tiles per second.

One core: OpenCV and numba run single-threaded here. The frame is measured cold (a new
world, nothing cached) and warm (its object cells cached, as for the next, overlapping
frame of a survey line). Last line: one JSON object.

    .venv/bin/python tools/bench_render.py [--tiles N] [--repeat K]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import cv2
import numpy as np

from flightstack.camera import DEFAULT_CAMERA
from flightstack.frames import quat_from_euler
from sitl.world import generate_world, render_frame, render_tiles

AREA = np.array([[0.0, 0.0], [0.0, 200.0], [150.0, 200.0], [150.0, 0.0]])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tiles", type=int, default=1000)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)

    # Warm the numba caches first: compile time is not render time.
    warm = generate_world(0, AREA)
    render_frame(warm, DEFAULT_CAMERA, np.array([75.0, 100.0, -30.0]), np.array([1.0, 0, 0, 0]))
    render_tiles(0, 8)

    cold, hot, insects = [], [], []
    for k in range(args.repeat):
        world = generate_world(100 + k, AREA)
        # Over the densest patch, with a small tilt and some yaw: the worst case.
        patch = max(world.patches, key=lambda p: p.count)
        pos = np.array([*patch.centroid_ne_m, -30.0])
        q = quat_from_euler(0.03, -0.02, 0.4 + k)
        rng = np.random.default_rng(k)
        t0 = time.perf_counter()
        render_frame(world, DEFAULT_CAMERA, pos, q, rng)
        cold.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        render_frame(world, DEFAULT_CAMERA, pos + np.array([2.0, 0.0, 0.0]), q, rng)
        hot.append(time.perf_counter() - t0)
        insects.append(patch.density_per_m2)
    t0 = time.perf_counter()
    tiles = render_tiles(1, args.tiles)
    tile_s = time.perf_counter() - t0

    print(f"frame {DEFAULT_CAMERA.image_width_px}x{DEFAULT_CAMERA.image_height_px} "
          f"over patches of {np.min(insects):.0f}-{np.max(insects):.0f} insects/m2")  # fmt: skip
    print(f"  cold (new world)     median {np.median(cold):.3f} s  max {np.max(cold):.3f} s")
    print(f"  warm (next frame)    median {np.median(hot):.3f} s  max {np.max(hot):.3f} s")
    print(f"tiles 128 px: {len(tiles)} in {tile_s:.2f} s, {len(tiles) / tile_s:.0f} /s, "
          f"{tiles.labels.mean():.0%} positive")  # fmt: skip
    result = {
        "render_frame_s": round(float(np.median(hot)), 4),
        "render_frame_cold_s": round(float(np.median(cold)), 4),
        "tiles_per_s": round(len(tiles) / tile_s, 1),
        "tile_positive_share": round(float(tiles.labels.mean()), 3),
    }
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
