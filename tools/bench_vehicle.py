"""SITL vehicle speed: a headless AUTO mission at full speed with all telemetry encoded, and
how well ``--speedup 10`` holds simulation time to ten times the wall clock with a live
MAVSDK client while the vehicle flies its mission.

    python tools/bench_vehicle.py [--skip-speedup] [--instance N] [--cold] [--breakdown]
                                  [--instructions]

The last line is one JSON object with ``headless_rtf`` and ``speedup10_error_pct``. The
headless figure is the steady-state speed: a short warm-up flight first loads the compiled
kernels from numba's cache, and the start-up heap is frozen out of the garbage collector's
full passes, as ``sitl`` does before it flies. ``--breakdown`` then flies it once more with
each part of the control cycle timed (``breakdown_us_per_cycle``: µs per 4 ms cycle).
``--instructions`` counts the instructions of a cycle under valgrind's callgrind
(``instructions_per_cycle``): the figure to compare code by on a machine whose speed varies.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from flightstack.heap import freeze_startup_heap
from mission.plan import load_plan
from sitl.mavlink.link import Link
from sitl.mavlink.server import VehicleServer
from sitl.mavlink.telemetry import GCS_RATES_HZ, ONBOARD_RATES_HZ
from sitl.mavlink.transport import LoopbackTransport
from sitl.pacing import Pacer
from sitl.runner import VehicleRunner, fly_plan
from sitl.vehicle.simulator import Simulator, SimulatorConfig

PLAN = Path(__file__).resolve().parents[1] / "mission" / "plans" / "demo.plan"


def _headless_vehicle() -> tuple[VehicleRunner, list[Link]]:
    """A vehicle whose two PX4 links encode every stream into loopback pipes, unpaced."""
    sim = Simulator(SimulatorConfig())
    links = [
        Link("onboard", LoopbackTransport.pair()[0], 1, rates_hz=dict(ONBOARD_RATES_HZ)),
        Link("gcs", LoopbackTransport.pair()[0], 1, rates_hz=dict(GCS_RATES_HZ)),
    ]
    return VehicleRunner(sim, VehicleServer(sim, links), Pacer(0.0)), links


def _start_mission(runner: VehicleRunner) -> None:
    """Load the demo plan, wait until the vehicle may arm, arm it and start the mission."""
    sim, autopilot = runner.sim, runner.sim.autopilot
    autopilot.mission.replace(load_plan(PLAN).items)
    runner.run(lambda: not autopilot.commander.arming_failures(
        autopilot.health(sim.time_s), sim.time_s), 60.0)  # fmt: skip
    autopilot.command(400, (1.0,), sim.time_s)
    autopilot.command(300, (0.0,), sim.time_s)


def warm_up(flight_s: float = 3.0) -> None:
    """The first seconds of the mission on a vehicle of its own: numba loads each compiled
    kernel from its on-disk cache at the kernel's first call (~0.4 s in all), a one-off
    start-up cost kept out of the speed figure."""
    runner, _ = _headless_vehicle()
    _start_mission(runner)
    runner.run(lambda: False, flight_s)


def fly_for(flight_s: float) -> None:
    """``--instructions``' flight: after a warm-up, ``flight_s`` of the mission from arming."""
    warm_up(0.5)
    runner, _ = _headless_vehicle()
    _start_mission(runner)
    freeze_startup_heap()
    runner.run(lambda: False, flight_s)


# What makes a callgrind count repeat (within 0.1 %): valgrind shows a CPU of its own, so
# kernels compiled for a generic CPU let its runs load numba's cache instead of compiling
# every kernel under valgrind; fixed string hashes give the same dict layouts; one BLAS
# thread keeps a spinning worker out of the count.
CALLGRIND_ENV = {"NUMBA_CPU_NAME": "generic", "PYTHONHASHSEED": "0", "OPENBLAS_NUM_THREADS": "1"}


def instructions_per_cycle(short_s: float = 10.0, long_s: float = 20.0) -> dict[str, float]:
    """Instructions per 4 ms control cycle under callgrind, deterministic where the wall clock
    of a shared machine is not: the difference of a ``long_s`` and a ``short_s`` flight from
    arming (``fly_for``, run side by side) over the cycles between them."""
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        raise SystemExit("--instructions needs valgrind (its callgrind tool) on the PATH")
    env = {**os.environ, **CALLGRIND_ENV}
    me = [sys.executable, str(Path(__file__).resolve())]
    quiet = subprocess.DEVNULL
    fill_cache = [*me, "--fly-for", "0.1"]  # compiles the generic kernels into numba's cache
    subprocess.run(fill_cache, check=True, env=env, stdout=quiet, stderr=quiet)
    with tempfile.TemporaryDirectory() as tmp:
        outs = [Path(tmp) / f"{i}.callgrind" for i in range(2)]
        callgrind = [valgrind, "--tool=callgrind"]
        commands = [
            [*callgrind, f"--callgrind-out-file={out}", *me, "--fly-for", str(seconds)]
            for out, seconds in zip(outs, (short_s, long_s), strict=True)
        ]
        runs = [subprocess.Popen(c, env=env, stdout=quiet, stderr=quiet) for c in commands]
        if [run.wait() for run in runs] != [0, 0]:
            raise SystemExit("a flight under callgrind failed")
        short, long = (_callgrind_total(out) for out in outs)
    config = SimulatorConfig()
    cycles = (long_s - short_s) / (config.dt_s * config.control_period_steps)
    return {"instructions_per_cycle": round((long - short) / cycles)}


def _callgrind_total(path: Path) -> int:
    """The instruction total on a callgrind output's ``summary:`` line."""
    for line in path.read_text().splitlines():
        if line.startswith("summary:"):
            return int(line.split()[1])
    raise SystemExit(f"no summary line in {path}")


def headless_rtf(warm: bool = True) -> dict[str, float]:
    """Fly the demo plan flat out (after ``warm_up``), every stream encoded on both links."""
    if warm:
        warm_up()
    runner, links = _headless_vehicle()
    freeze_startup_heap()  # as the vehicle process does before it flies (flightstack.heap)
    cpu_started = time.process_time()  # the machine may be shared: CPU time says more
    report = fly_plan(runner, load_plan(PLAN).items)
    cpu_s = time.process_time() - cpu_started
    sent = sum(link.stats.sent for link in links)
    return {
        "headless_rtf": round(report.sim_s / report.wall_s, 2),
        "headless_sim_s": round(report.sim_s, 1),
        "headless_wall_s": round(report.wall_s, 2),
        "headless_cpu_rtf": round(report.sim_s / cpu_s, 2),
        "headless_messages_per_sim_s": round(sent / report.sim_s, 1),
        "headless_mission_ok": report.ok,
    }


def _time_calls(obj: object, method: str, totals_s: dict[str, float], key: str) -> None:
    """Replace ``obj.method`` (on this instance only) by a wrapper adding its wall time to
    ``totals_s[key]``."""
    call = getattr(obj, method)
    clock = time.perf_counter

    def timed(*args: Any, **kwargs: Any) -> Any:
        started = clock()
        try:
            return call(*args, **kwargs)
        finally:
            totals_s[key] = totals_s.get(key, 0.0) + clock() - started

    setattr(obj, method, timed)


def cycle_breakdown() -> dict[str, Any]:
    """Where a control cycle's time goes: the headless mission once more, each part of the
    run loop timed (the timers add ~0.2 µs a call). ``control.*`` are parts of ``control``."""
    runner, _ = _headless_vehicle()
    sim, server = runner.sim, runner.server
    autopilot = sim.autopilot
    totals_s: dict[str, float] = {}
    for obj, method, key in (
        (server, "poll", "poll"),
        (autopilot, "control", "control"),
        (autopilot.navigator, "update", "control.navigator"),
        (autopilot.position_loop, "update", "control.position_loop"),
        (autopilot.attitude_loop, "update", "control.attitude_loop"),
        (autopilot.allocator, "rotor_speeds", "control.allocator"),
        # The sliding-mode loop allocates its own torque (one compiled call for both).
        (autopilot.attitude_loop, "rotor_speeds", "control.attitude_loop+allocator"),
        (sim.wind, "sample", "wind"),
        (sim.plant, "step_many", "plant"),
        # The sensing step: sensors and estimator (in the usual cycle the IMU reading and
        # the EKF's prediction are one compiled call), of which the estimator's own calls
        # (the aiding samples' corrections, and every sample until the filter runs).
        (sim, "_sense", "sense"),
        (autopilot, "sense", "sense.estimator"),
        (server, "publish", "publish"),
    ):
        _time_calls(obj, method, totals_s, key)
    freeze_startup_heap()
    cycles_before = sim.plant.clock.steps
    report = fly_plan(runner, load_plan(PLAN).items)
    cycles = (sim.plant.clock.steps - cycles_before) / sim.config.control_period_steps
    top = sum(v for k, v in totals_s.items() if "." not in k)
    totals_s["other"] = report.wall_s - top
    us = {k: round(v / cycles * 1e6, 2) for k, v in totals_s.items()}
    cycle_us = round(report.wall_s / cycles * 1e6, 1)
    return {"breakdown_us_per_cycle": us, "breakdown_cycle_us": cycle_us}


async def _watch_sim_time_in_flight(seconds: float, instance: int) -> tuple[float, float]:
    """Arm, start the vehicle's mission and compare HIGHRES_IMU time with the wall clock."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(f"udpin://0.0.0.0:{14540 + instance}")
        drone = await sdk.first_autopilot(timeout_s=20.0)
        if drone is None:
            raise RuntimeError("MAVSDK found no autopilot")
        telemetry = TelemetryAsync(drone)
        async for health in telemetry.subscribe_health_all_ok():
            if health:
                break
        await ActionAsync(drone).arm()
        await MissionRawAsync(drone).start_mission()
        first: tuple[float, float] | None = None
        async for imu in telemetry.subscribe_imu():  # HIGHRES_IMU, stamped in sim time
            now = time.monotonic()
            if first is None:
                first = (now, imu.timestamp_us * 1e-6)
            elif now - first[0] >= seconds:
                return now - first[0], imu.timestamp_us * 1e-6 - first[1]
    raise RuntimeError("telemetry stopped")


def speedup10_error(seconds: float = 10.0, instance: int = 8) -> dict[str, float]:
    """The demo mission flown at ``--speedup 10`` while MAVSDK watches."""
    process = subprocess.Popen(
        [sys.executable, "-m", "sitl", "--instance", str(instance), "--speedup", "10", "--plan",
         str(PLAN)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        wall, sim = asyncio.run(_watch_sim_time_in_flight(seconds, instance))
    finally:
        process.terminate()
        process.wait(timeout=10)
    achieved = sim / wall
    return {
        "speedup10_achieved": round(achieved, 2),
        "speedup10_error_pct": round(abs(achieved - 10.0) / 10.0 * 100, 1),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-speedup", action="store_true", help="headless figure only")
    parser.add_argument("--instance", type=int, default=8, help="SITL instance for --speedup")
    parser.add_argument(
        "--cold", action="store_true", help="no warm-up: kernel loading counts in the figure"
    )
    parser.add_argument(
        "--breakdown", action="store_true", help="then time each part of the control cycle"
    )
    parser.add_argument(
        "--instructions", action="store_true", help="then count a cycle's instructions (valgrind)"
    )
    parser.add_argument("--fly-for", type=float, help=argparse.SUPPRESS)  # its flights
    args = parser.parse_args(argv)
    if args.fly_for is not None:
        if not 0 < args.fly_for < 3600:
            parser.error(
                f"--fly-for must be a number of seconds in (0, 3600), got {args.fly_for:g}"
            )
        fly_for(args.fly_for)
        return 0
    figures: dict[str, Any] = dict(headless_rtf(warm=not args.cold))
    print(
        f"headless mission: {figures['headless_sim_s']} s simulated in "
        f"{figures['headless_wall_s']} s = {figures['headless_rtf']}x real time "
        f"({figures['headless_messages_per_sim_s']} MAVLink messages per simulated second)"
    )
    if args.breakdown:
        figures.update(cycle_breakdown())
        print(f"one control cycle (timed flight): {figures['breakdown_cycle_us']} µs")
        for part, us in sorted(figures["breakdown_us_per_cycle"].items(), key=lambda kv: -kv[1]):
            print(f"  {part:24s} {us:7.2f} µs")
    if args.instructions:
        figures.update(instructions_per_cycle())
        count = figures["instructions_per_cycle"]
        print(f"one control cycle under callgrind: {count} instructions")
    if not args.skip_speedup:
        figures.update(speedup10_error(instance=args.instance))
        print(
            f"--speedup 10 with a live MAVSDK client: {figures['speedup10_achieved']}x "
            f"({figures['speedup10_error_pct']} % off)"
        )
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
