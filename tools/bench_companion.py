"""The companion computer's speed and loop timing.

    python tools/bench_companion.py [--seconds S] [--speedup 10] [--rate 100] [--trajectory hover]
                                    [--instance 70] [--flights N] [--realtime-priority P]
                                    [--vehicle-priority P] [--skip-flight]

1. Control step: what the companion does per setpoint (feed the EKF the IMU samples since the
   last tick, the reference, the ASMC position loop, encoding SET_ATTITUDE_TARGET), timed on
   sensor readings recorded from an in-process flight at 100 Hz. Target: median <= 200 µs.
2. ``--flights N`` real flights: ``sitl --speedup K`` (its .tlog on) and ``flightstack fly
   --rate R`` over UDP. From the companion's side: the share of setpoints sent within one
   period of their estimate (target >= 99.9 %), the estimate's age counting the time its
   telemetry waited in the socket (kernel receive stamps), and the longest gap between
   setpoints in vehicle ms (target <= 250); from the vehicle's side: the longest gap between
   setpoints as received, in simulation ms (its tlog is stamped in simulation time). Each
   flight's load average (1 min) is reported with it: the figures depend on the machine,
   and so are the CPU time the host's hypervisor took from this virtual machine during the
   flight (``host_steal_ms``, all CPUs, from /proc/stat; 0 on bare metal) and the times the
   companion was preempted (``companion_involuntary_switches``).
   The companion flies in ``flightstack fly``'s default real-time mode (SCHED_FIFO 20 and a
   wake-up latency request, root only); ``--realtime-priority 0`` flies it time-shared.
   The vehicle runs time-shared, ``sitl``'s default; ``--vehicle-priority P`` gives it
   ``sitl --realtime-priority P`` (10 keeps it on time on a busy computer, below the
   companion).

The last line is one JSON object; its keys carry their units (``flights``: one object each,
the top-level flight figures are the worst of them).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MAVLINK20", "1")

from flightstack.airframe import load_airframe
from flightstack.companion.link import VehicleLink
from flightstack.companion.loop import ControlLoop
from flightstack.controllers.catalog import build_controller
from flightstack.estimation import Ekf
from flightstack.measurements import SensorReadings
from flightstack.reference import Helix
from flightstack.scheduling import DEFAULT_REALTIME_PRIORITY
from sitl import dynamics
from sitl.plant import Plant
from sitl.sensors import GpsNoise, SensorSuite

HELIX = Helix((-3.0, 0.0, -5.0), 3.0, 20.0, 0.2, 0.0)


class _NullTransport:
    def send(self, data: bytes) -> None:
        pass

    def receive(self, timeout_s: float) -> list[bytes]:
        return []

    def close(self) -> None:
        pass


def record(seconds: float, seed: int = 0) -> list[SensorReadings]:
    """Sensor readings at the IMU rate (250 Hz) along the helix, flown with the true state."""
    frame = load_airframe("iris")
    plant = Plant(frame, state=dynamics.hover_state(frame, tuple(HELIX(0.0).pos_ned_m)))
    sensors = SensorSuite(np.random.default_rng(seed), gps_noise=GpsNoise.rtk())
    controller = build_controller("asmc", frame)
    out = []
    command = np.full(4, frame.hover_rotor_speed_radps)
    for k in range(int(seconds / 0.001)):
        r = sensors.sample(plant.time_s, plant.state, plant.specific_force_frd_mps2)
        if k % 4 == 0:
            command = controller.update(plant.state, HELIX(plant.time_s), 0.004)
            out.append(r)
        elif r.gps is not None or r.mag is not None or r.baro is not None:
            out.append(SensorReadings(None, r.gps, r.baro, r.mag))
        plant.step(command)
    return out


def time_control_step(seconds: float) -> dict[str, float]:
    frame = load_airframe("iris")
    readings = record(seconds)
    loop = ControlLoop(build_controller("asmc", frame), Ekf(), frame, rate_hz=100.0)
    link = VehicleLink(_NullTransport())
    link.target_system = 1
    timings = []
    started = time.perf_counter()
    for r in readings:
        loop.feed(r)
        tick = loop.due()
        if tick is None:
            continue
        assert loop.time_s is not None
        out = loop.step(tick, HELIX(loop.time_s))
        q = out.target.q_frd_to_ned
        w = out.target.body_rate_frd_radps
        link.send_attitude_target(
            int(out.time_s * 1e3), (q[0], q[1], q[2], q[3]), out.thrust_normalised,
            (w[0], w[1], w[2]),
        )  # fmt: skip
        now = time.perf_counter()
        timings.append(now - started)
        started = now
    us = np.array(timings[len(timings) // 10 :]) * 1e6  # without the warm-up
    return {
        "control_step_us_median": round(float(np.median(us)), 1),
        "control_step_us_p99": round(float(np.percentile(us, 99)), 1),
        "control_steps": int(us.size),
    }


def vehicle_side_gaps_ms(tlog: Path) -> float:
    """Longest gap between SET_ATTITUDE_TARGETs the vehicle received, in simulation ms,
    within the companion's stream (gaps over 1 s separate the streams of a run)."""
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog))
    stamps = []
    while (m := log.recv_match(type="SET_ATTITUDE_TARGET")) is not None:
        stamps.append(m._timestamp)
    gaps = np.diff(np.array(stamps)) * 1e3
    inside = gaps[gaps < 1000.0]
    return round(float(inside.max()), 1) if inside.size else float("nan")


def host_steal_s() -> float:
    """CPU time the hypervisor has taken from this machine's CPUs since boot (/proc/stat's
    steal column, summed over CPUs); 0.0 where the kernel does not report it."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
    except OSError:
        return 0.0
    steal_ticks = int(fields[8]) if len(fields) > 8 else 0
    return steal_ticks / os.sysconf("SC_CLK_TCK")


def fly(
    speedup: float,
    rate: float,
    trajectory: str,
    instance: int,
    priority: int,
    vehicle_priority: int = 0,
) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        vehicle_log = Path(tmp) / "vehicle"
        vehicle = subprocess.Popen(
            [sys.executable, "-m", "sitl", "--instance", str(instance), "--speedup", str(speedup),
             "--log", str(vehicle_log), "--realtime-priority", str(vehicle_priority)],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        steal_before_s = host_steal_s()
        switches_before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_nivcsw
        try:
            run = subprocess.run(
                [sys.executable, "-m", "flightstack", "fly", "--connect",
                 f"udpin://0.0.0.0:{14540 + instance}", "--trajectory", trajectory, "--rate",
                 str(rate), "--realtime-priority", str(priority), "--json"],
                capture_output=True, text=True, timeout=600,
            )  # fmt: skip
            # Only the companion has been waited for yet: the children's usage is its own.
            switches = resource.getrusage(resource.RUSAGE_CHILDREN).ru_nivcsw - switches_before
            steal_ms = (host_steal_s() - steal_before_s) * 1e3
        finally:
            vehicle.terminate()
            vehicle.wait(timeout=10)
        if run.returncode != 0:
            raise SystemExit(f"bench flight failed: {run.stderr.strip().splitlines()[-1:]}")
        summary = json.loads(run.stdout.strip().splitlines()[-1])
        return {
            "load_avg_1min": round(os.getloadavg()[0], 2),
            "host_steal_ms": round(steal_ms),
            "companion_involuntary_switches": switches,
            "speedup": speedup,
            "realtime_priority": priority,
            "vehicle_realtime_priority": vehicle_priority,
            "rate_hz": rate,
            "setpoints": summary["setpoints_sent"],
            "within_one_period_pct": summary["within_one_period_pct"],
            "max_setpoint_gap_ms": summary["max_setpoint_gap_ms"],
            "period_ms_mean": summary["period_ms_mean"],
            "deadline_misses": summary["deadline_misses"],
            "estimate_age_ms_p50": summary["estimate_age_ms_p50"],
            "estimate_age_ms_p99": summary["estimate_age_ms_p99"],
            "vehicle_max_setpoint_gap_ms": vehicle_side_gaps_ms(vehicle_log / "onboard.tlog"),
            "pos_rmse_m": summary["pos_rmse_m"],
        }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="recorded flight to time")
    parser.add_argument("--speedup", type=float, default=10.0)
    parser.add_argument("--rate", type=float, default=100.0)
    parser.add_argument("--trajectory", default="hover")
    parser.add_argument("--instance", type=int, default=70, help="sitl instance (70-79)")
    parser.add_argument("--flights", type=int, default=1, help="flights to fly, one by one")
    parser.add_argument("--skip-flight", action="store_true", help="only the control step")
    parser.add_argument(
        "--realtime-priority",
        type=int,
        default=DEFAULT_REALTIME_PRIORITY,
        help="the companion's real-time mode (SCHED_FIFO priority; 0: time-shared), as fly's",
    )
    parser.add_argument(
        "--vehicle-priority",
        type=int,
        default=0,
        help="the vehicle's sitl --realtime-priority (0: time-shared, sitl's default)",
    )
    args = parser.parse_args(argv)
    for name, value in (("--seconds", args.seconds), ("--speedup", args.speedup),
                        ("--rate", args.rate), ("--flights", args.flights)):  # fmt: skip
        if not (math.isfinite(value) and value > 0):
            parser.error(f"{name} must be a positive number, got {value:g}")
    figures: dict[str, float | str] = dict(time_control_step(args.seconds))
    print(
        f"control step (EKF since the last tick + reference + ASMC position loop + "
        f"SET_ATTITUDE_TARGET): median {figures['control_step_us_median']} µs, "
        f"p99 {figures['control_step_us_p99']} µs (target median <= 200 µs)"
    )
    if not args.skip_flight:
        flights = []
        for _ in range(args.flights):
            flight = fly(
                args.speedup, args.rate, args.trajectory, args.instance, args.realtime_priority,
                args.vehicle_priority,
            )  # fmt: skip
            flights.append(flight)
            print(
                f"flight ({args.trajectory}) at --speedup {args.speedup:g}, {args.rate:g} Hz, "
                f"SCHED_FIFO priority {args.realtime_priority} (vehicle "
                f"{args.vehicle_priority or 'time-shared'}), load {flight['load_avg_1min']}: "
                f"{flight['setpoints']} setpoints, {flight['within_one_period_pct']} % within "
                f"one period of their estimate (target >= 99.9 %), longest gap "
                f"{flight['max_setpoint_gap_ms']} vehicle ms (target <= 250; as the vehicle "
                f"received them: {flight['vehicle_max_setpoint_gap_ms']} ms), mean period "
                f"{flight['period_ms_mean']} ms, {flight['deadline_misses']} deadline misses; "
                f"host steal {flight['host_steal_ms']} ms, companion preempted "
                f"{flight['companion_involuntary_switches']} times"
            )
        worst = dict(flights[0])
        for flight in flights[1:]:
            for key, value in flight.items():
                if key == "within_one_period_pct":
                    worst[key] = min(worst[key], value)
                elif key.endswith(("gap_ms", "steal_ms", "switches")) or key.startswith(
                    "estimate_age"
                ):
                    worst[key] = max(worst[key], value)
        figures.update(worst)
        figures["flights"] = flights  # type: ignore[assignment]
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
