"""Mission transfer: a 500-item upload to the SITL over loopback, and the success rate of
upload + download under 20 % random loss in both directions (seeded in-memory trials).

    python tools/bench_upload.py [--repeats 5] [--trials 1000] [--items 100] [--instance 38]
                                 [--skip-sitl] [--mavsdk-budget]

The SITL runs as its own process at ``--speedup 1`` (real time) on PX4 SITL instance
``--instance``; ``mission.transfer`` connects as a GCS on 14540 + instance. The lossy
trials drive the vehicle's real ``MissionServer`` through ``SimulatedVehicleLink``; a trial
succeeds when the upload is acknowledged and the downloaded mission equals the uploaded
one item for item. ``--mavsdk-budget`` adds the same trials with MAVSDK's budget (0.5 s
timeout, 5 retries, one item at a time, no second attempt) for comparison.

The last line is one JSON object with ``upload_500_s`` and ``lossy_success_pct``.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import time
from collections import Counter

import numpy as np

from mission.transfer import (
    RetryPolicy,
    TransferError,
    download_mission,
    same_mission,
    upload_mission,
)
from mission.vehicle_link import SimulatedVehicleLink, VehicleLink
from sitl.vehicle import mission_items as mi
from sitl.vehicle.mission_items import MissionItem


def survey_items(n: int, lat_deg: float = 9.6, lon_deg: float = 41.85) -> list[MissionItem]:
    """A lawnmower survey of ``n`` items: takeoff, speed, camera on, waypoints, off, RTL."""
    if n < 6:
        raise ValueError(f"a survey needs at least 6 items, got {n}")
    lat0, lon0 = round(lat_deg * 1e7), round(lon_deg * 1e7)
    items = [
        MissionItem(0, mi.FRAME_GLOBAL_RELATIVE_ALT_INT, mi.NAV_TAKEOFF, 1, 1,
                    0.0, 0.0, 0.0, math.nan, lat0, lon0, 30.0),
        MissionItem(1, mi.FRAME_MISSION, mi.DO_CHANGE_SPEED, 0, 1, 1.0, 8.0, -1.0, 0.0, 0, 0, 0.0),
        MissionItem(2, mi.FRAME_MISSION, mi.DO_SET_CAM_TRIGG_DIST, 0, 1,
                    17.3, 0.0, 1.0, 0.0, 0, 0, 0.0),
    ]  # fmt: skip
    for seq in range(3, n - 2):
        leg, end = divmod(seq - 3, 2)
        east = (leg % 2) ^ end
        items.append(
            MissionItem(seq, mi.FRAME_GLOBAL_RELATIVE_ALT_INT, mi.NAV_WAYPOINT, 0, 1,
                        0.0, 2.0, 0.0, math.nan, lat0 + 2000 * leg, lon0 + 30000 * east, 30.0)
        )  # fmt: skip
    items.append(
        MissionItem(n - 2, mi.FRAME_MISSION, mi.DO_SET_CAM_TRIGG_DIST, 0, 1,
                    0.0, 0.0, 1.0, 0.0, 0, 0, 0.0)
    )  # fmt: skip
    items.append(
        MissionItem(n - 1, mi.FRAME_MISSION, mi.NAV_RETURN_TO_LAUNCH, 0, 1,
                    0.0, 0.0, 0.0, 0.0, 0, 0, 0.0)
    )  # fmt: skip
    return items


def bench_sitl(instance: int, repeats: int) -> dict[str, float | int | bool]:
    """Upload 500 items ``repeats`` times to a real-time SITL; check one by downloading."""
    items = survey_items(500)
    process = subprocess.Popen(
        [sys.executable, "-m", "sitl", "--instance", str(instance), "--speedup", "1"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        with VehicleLink.connect(f"udpin://0.0.0.0:{14540 + instance}", 30.0) as link:
            times, windowed1 = [], []
            for _ in range(repeats):
                times.append(upload_mission(link, items).stats.elapsed_s)
            for _ in range(max(1, repeats // 2)):
                one = RetryPolicy(window=1)
                windowed1.append(upload_mission(link, items, policy=one).stats.elapsed_s)
            started = time.monotonic()
            back = download_mission(link)
            download_s = time.monotonic() - started
    finally:
        process.terminate()
        process.wait(timeout=10)
    return {
        "upload_500_s": round(statistics.median(times), 3),
        "upload_500_max_s": round(max(times), 3),
        "upload_500_window1_s": round(statistics.median(windowed1), 3),
        "download_500_s": round(download_s, 3),
        "download_500_equal": same_mission(items, back),
    }


def lossy_trials(trials: int, n_items: int, loss: float, policy: RetryPolicy) -> dict[str, object]:
    """Seeded trials (seed = trial number) of upload then download at ``loss`` each way."""
    items = survey_items(n_items)
    ok = 0
    sim_s: list[float] = []
    attempts: Counter[int] = Counter()
    failures: Counter[str] = Counter()
    started = time.perf_counter()
    for seed in range(trials):
        link = SimulatedVehicleLink(loss=loss, rng=np.random.default_rng(seed))
        try:
            report = upload_mission(link, items, policy=policy)
            back = download_mission(link, policy=policy)
        except TransferError as exc:
            failures[type(exc).__name__] += 1
            continue
        attempts[report.stats.attempts] += 1
        if same_mission(items, back):
            ok += 1
            sim_s.append(link.now())
        else:
            failures["mismatch"] += 1
    return {
        "success_pct": round(100.0 * ok / trials, 2),
        "trials": trials,
        "items": n_items,
        "loss_pct": round(100 * loss, 1),
        "median_sim_s": round(statistics.median(sim_s), 2) if sim_s else math.nan,
        "uploads_needing_retry": sum(c for a, c in attempts.items() if a > 1),
        "failures": dict(failures),
        "wall_s": round(time.perf_counter() - started, 2),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--trials", type=int, default=1000)
    parser.add_argument("--items", type=int, default=100, help="items per lossy trial")
    parser.add_argument("--loss", type=float, default=0.2)
    parser.add_argument("--instance", type=int, default=38)
    parser.add_argument("--skip-sitl", action="store_true")
    parser.add_argument("--mavsdk-budget", action="store_true")
    args = parser.parse_args(argv)

    figures: dict[str, object] = {}
    if not args.skip_sitl:
        sitl = bench_sitl(args.instance, args.repeats)
        print(
            f"500-item upload to the SITL (real time, loopback): median {sitl['upload_500_s']} s, "
            f"max {sitl['upload_500_max_s']} s over {args.repeats}; one item at a time "
            f"{sitl['upload_500_window1_s']} s; download {sitl['download_500_s']} s, "
            f"equal: {sitl['download_500_equal']}"
        )
        figures.update(sitl)
    lossy = lossy_trials(args.trials, args.items, args.loss, RetryPolicy())
    print(
        f"{lossy['trials']} seeded trials, {lossy['items']} items, {lossy['loss_pct']} % loss "
        f"each way: {lossy['success_pct']} % uploaded and downloaded equal (median "
        f"{lossy['median_sim_s']} s simulated; {lossy['uploads_needing_retry']} uploads "
        f"needed a second attempt; failures {lossy['failures']}; {lossy['wall_s']} s wall)"
    )
    figures["lossy_success_pct"] = lossy["success_pct"]
    figures["lossy_trials"] = lossy["trials"]
    figures["lossy_items"] = lossy["items"]
    figures["lossy_loss_pct"] = lossy["loss_pct"]
    figures["lossy_median_sim_s"] = lossy["median_sim_s"]
    if args.mavsdk_budget:
        budget = RetryPolicy(
            timeout_s=0.5, min_timeout_s=0.5, patience_s=3.0, attempts=1, window=1
        )  # 0.5 s × (1 + 5 retries)
        mavsdk = lossy_trials(args.trials, args.items, args.loss, budget)
        print(f"same trials with MAVSDK's budget: {mavsdk['success_pct']} % ({mavsdk['failures']})")
        figures["lossy_mavsdk_budget_success_pct"] = mavsdk["success_pct"]
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
