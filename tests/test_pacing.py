"""The pacer and the run loop: simulation time at the speedup, and no sprint after a stall."""

from dataclasses import dataclass, field

import pytest

from sitl.pacing import Pacer
from sitl.runner import REANCHOR_LAG_S, VehicleRunner


@dataclass
class FakeClock:
    now_s: float = 100.0
    sleeps: list[float] = field(default_factory=list)

    def __call__(self) -> float:
        return self.now_s

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.now_s += seconds


@dataclass
class FakeSim:
    clock: FakeClock
    stall_at_cycle: int
    time_s: float = 0.0
    cycles: int = 0

    def cycle(self) -> None:
        self.cycles += 1
        self.time_s += 0.004
        if self.cycles == self.stall_at_cycle:
            self.clock.now_s += 0.050  # the process was descheduled for 50 ms


class FakeServer:
    def poll(self) -> None:
        pass

    def publish(self) -> None:
        pass


def test_pacer_holds_simulation_time_to_the_speedup():
    clock = FakeClock()
    pacer = Pacer(2.0, clock, clock.sleep)
    pacer.wait_until(0.0)
    assert pacer.wait_until(1.0) == 0.0 and clock.now_s == pytest.approx(100.5)
    clock.now_s += 0.2
    assert pacer.wait_until(1.2) == pytest.approx(0.1)  # behind: no sleep, the lag returned


def test_after_a_stall_the_run_loop_carries_on_from_now_instead_of_sprinting():
    clock = FakeClock()
    sim = FakeSim(clock, stall_at_cycle=10)
    runner = VehicleRunner(sim, FakeServer(), Pacer(1.0, clock, clock.sleep))  # type: ignore[arg-type]
    runner.run(lambda: False, timeout_sim_s=0.2)
    assert runner.lag_max_s == pytest.approx(0.046, abs=1e-6) and runner.lag_max_s > REANCHOR_LAG_S
    # Every cycle after the stall slept its 4 ms again: no burst of unpaced cycles.
    assert len(clock.sleeps) >= sim.cycles - 2
    assert all(s == pytest.approx(0.004) for s in clock.sleeps[10:])
