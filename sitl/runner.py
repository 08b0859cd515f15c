"""Running the vehicle: the simulation paced against the wall clock, its MAVLink links served.

``VehicleRunner`` owns a ``Simulator``, a ``VehicleServer`` and a ``Pacer``: each control
period it serves the links (receive, then publish what is due) and lets the pacer hold
simulation time at ``speedup`` × real time. ``fly_plan`` is the headless mission job:
load a plan, arm, fly it, land, disarm.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from sitl.mavlink.link import Link
from sitl.mavlink.server import VehicleServer
from sitl.mavlink.telemetry import GCS_RATES_HZ, ONBOARD_RATES_HZ
from sitl.mavlink.transport import UdpTransport
from sitl.pacing import Pacer
from sitl.vehicle.commander import CommandResult
from sitl.vehicle.mission_items import MissionItem
from sitl.vehicle.simulator import Simulator


def px4_links(instance: int, system_id: int, host: str = "127.0.0.1") -> list[Link]:
    """PX4 SITL instance ``instance``'s two UDP links: API/offboard (local 14580+i → remote
    14540+i) and GCS (local 18570+i → remote 14550)."""
    api = UdpTransport((host, 14580 + instance), (host, 14540 + instance))
    gcs = UdpTransport((host, 18570 + instance), (host, 14550))
    return [
        Link("onboard", api, system_id, rates_hz=dict(ONBOARD_RATES_HZ)),
        Link("gcs", gcs, system_id, rates_hz=dict(GCS_RATES_HZ)),
    ]


@dataclass
class RunReport:
    sim_s: float
    wall_s: float
    lag_max_s: float


#: Wall-clock lag beyond which the pacer re-anchors instead of catching up.
REANCHOR_LAG_S = 0.002


class VehicleRunner:
    def __init__(self, sim: Simulator, server: VehicleServer, pacer: Pacer) -> None:
        self.sim = sim
        self.server = server
        self.pacer = pacer
        self.lag_max_s = 0.0

    def run(self, until: Callable[[], bool], timeout_sim_s: float) -> RunReport:
        """Step until ``until()`` is true or ``timeout_sim_s`` of simulation time passed."""
        started = time.perf_counter()
        sim, server, pacer = self.sim, self.server, self.pacer
        now_s = sim.time_s  # only ``sim.cycle`` moves it: read once a cycle (250 Hz)
        end = now_s + timeout_sim_s
        while now_s < end and not until():
            server.poll()
            sim.cycle()
            server.publish()
            now_s = sim.time_s
            lag = pacer.wait_until(now_s)
            self.lag_max_s = max(self.lag_max_s, lag)
            if lag > REANCHOR_LAG_S:
                # Late by more than a few cycles: carry on from now rather than sprint,
                # which would send the clients a burst of stale telemetry.
                pacer.restart(now_s)
        return RunReport(sim.time_s, time.perf_counter() - started, self.lag_max_s)


@dataclass
class MissionReport:
    landed: bool
    disarmed: bool
    items_reached: int
    items_total: int
    sim_s: float
    wall_s: float
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.landed and self.disarmed and not self.reason


def fly_plan(
    runner: VehicleRunner, items: tuple[MissionItem, ...], timeout_sim_s: float = 1800.0
) -> MissionReport:
    """Upload ``items`` to the vehicle, arm when healthy, fly them in AUTO.MISSION, wait for
    touchdown and disarm; a failure says why."""
    sim = runner.sim
    autopilot = sim.autopilot
    started = time.perf_counter()
    autopilot.mission.replace(items)
    first_reached = len(runner.server.items_reached)

    def report(reason: str = "") -> MissionReport:
        reached = set(runner.server.items_reached[first_reached:])
        return MissionReport(
            landed=autopilot.land_detector.landed, disarmed=not autopilot.commander.armed,
            items_reached=len(reached), items_total=len(items), sim_s=sim.time_s,
            wall_s=time.perf_counter() - started, reason=reason,
        )  # fmt: skip

    def arming_failures() -> list[str]:
        return autopilot.commander.arming_failures(autopilot.health(sim.time_s), sim.time_s)

    def healthy() -> bool:
        return not arming_failures()

    problem = autopilot.mission_problem()
    if problem is not None:
        return report(f"the mission cannot start: {problem}")
    runner.run(healthy, 60.0)
    if not healthy():
        return report(
            "never became ready to arm: "
            + "; ".join(
                autopilot.commander.arming_failures(autopilot.health(sim.time_s), sim.time_s)
            )
        )
    if autopilot.command(400, (1.0,), sim.time_s) is not CommandResult.ACCEPTED:
        return report("arming was refused: " + "; ".join(autopilot.commander.last_arming_failures))
    if autopilot.command(300, (0.0,), sim.time_s) is not CommandResult.ACCEPTED:
        return report("the mission could not start")

    runner.run(lambda: not autopilot.commander.armed, timeout_sim_s)
    if autopilot.commander.armed:
        return report(f"still armed after {timeout_sim_s:g} s of flight")
    return report()
