"""Plant speed: steps per second and real-time factor at 1 kHz, batched vehicle-steps per second.

With the optional ``rotorpy`` package installed (``pip install -e '.[bench]'``), RotorPy's
Multirotor is stepped too, at the same step size on the same input sequence, with the Iris's
parameters, and the ratio of the two speeds is printed. The last line is one JSON object.

    python tools/bench_sitl.py [--steps N] [--batch-steps N]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from flightstack.airframe import Airframe, load_airframe
from sitl import dynamics
from sitl.batch import BatchedPlant
from sitl.plant import Plant

DT_S = 0.001


def input_sequence(
    airframe: Airframe, steps: int, hold_steps: int = 50, seed: int = 0
) -> np.ndarray:
    """Rotor speed commands around hover, each held ``hold_steps`` steps, shape (steps, 4)."""
    rng = np.random.default_rng(seed)
    holds = rng.uniform(0.95, 1.05, (steps // hold_steps + 1, 4)) * airframe.hover_rotor_speed_radps
    return np.repeat(holds, hold_steps, axis=0)[:steps]


def start_state(airframe: Airframe) -> np.ndarray:
    return dynamics.hover_state(airframe, (0.0, 0.0, -1000.0))


def bench_single(airframe: Airframe, commands: np.ndarray) -> float:
    plant = Plant(airframe, DT_S, start_state(airframe))
    plant.step(commands[0])  # compile outside the clock
    started = time.perf_counter()
    for cmd in commands:
        plant.step(cmd)
    return len(commands) / (time.perf_counter() - started)


def bench_batched(airframe: Airframe, n: int, steps: int) -> float:
    batch = BatchedPlant(airframe, n, DT_S, np.tile(start_state(airframe), (n, 1)))
    commands = np.tile(input_sequence(airframe, steps)[:, None, :], (1, n, 1))
    batch.step(commands[0])
    started = time.perf_counter()
    for cmd in commands:
        batch.step(cmd)
    return n * steps / (time.perf_counter() - started)


def rotorpy_params(airframe: Airframe) -> dict:
    """The airframe in RotorPy's parameter dictionary (its body frame is FLU: flip y and z)."""
    jx, jy, jz = airframe.inertia_kgm2
    return {
        "mass": airframe.mass_kg, "Ixx": jx, "Iyy": jy, "Izz": jz,
        "Ixy": 0.0, "Iyz": 0.0, "Ixz": 0.0,
        "num_rotors": 4, "rotor_radius": airframe.rotor_radius_m,
        "rotor_pos": {
            f"r{i + 1}": np.array([r.position_frd_m[0], -r.position_frd_m[1], 0.0])
            for i, r in enumerate(airframe.rotors)
        },
        "rotor_directions": np.array([-r.spin for r in airframe.rotors]),
        "rI": np.zeros(3),
        "c_Dx": airframe.quadratic_drag_ns2pm2[0], "c_Dy": airframe.quadratic_drag_ns2pm2[1],
        "c_Dz": airframe.quadratic_drag_ns2pm2[2],
        "k_eta": airframe.thrust_coefficient, "k_m": airframe.torque_coefficient,
        "k_d": 0.0, "k_z": 0.0, "k_h": 0.0, "k_flap": 0.0,
        "tau_m": airframe.motor_time_constant_up_s,
        "rotor_speed_min": airframe.rotor_speed_min_radps,
        "rotor_speed_max": airframe.rotor_speed_max_radps,
        "motor_noise_std": 0.0, "k_w": 1.0, "k_v": 10.0, "kp_att": 544.0, "kd_att": 46.64,
    }  # fmt: skip


def bench_rotorpy(airframe: Airframe, commands: np.ndarray) -> float | None:
    try:
        from rotorpy.vehicles.multirotor import Multirotor
    except ImportError:
        return None
    hover = airframe.hover_rotor_speed_radps
    state = {
        "x": np.array([0.0, 0.0, 1000.0]), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]),
        "w": np.zeros(3), "wind": np.zeros(3), "rotor_speeds": np.full(4, hover),
    }  # fmt: skip
    vehicle = Multirotor(rotorpy_params(airframe), initial_state=state)
    started = time.perf_counter()
    for cmd in commands:
        state = vehicle.step(state, {"cmd_motor_speeds": cmd}, DT_S)
    return len(commands) / (time.perf_counter() - started)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--airframe", default="iris")
    parser.add_argument("--steps", type=int, default=200_000, help="single-vehicle steps")
    parser.add_argument("--batch-steps", type=int, default=200, help="steps of the N=10000 batch")
    parser.add_argument("--rotorpy-steps", type=int, default=3_000)
    args = parser.parse_args(argv)
    if min(args.steps, args.batch_steps, args.rotorpy_steps) < 1:
        parser.error("step counts must be >= 1")
    airframe = load_airframe(args.airframe)
    commands = input_sequence(airframe, args.steps)

    single = bench_single(airframe, commands)
    print(
        f"single vehicle ({airframe.name}, RK4 at {1 / DT_S:.0f} Hz): {single:,.0f} steps/s, "
        f"{single * DT_S:,.0f}x real time"
    )
    batched = {}
    for n, steps in (
        (1, 20 * args.batch_steps),
        (100, 5 * args.batch_steps),
        (10_000, args.batch_steps),
    ):
        batched[n] = bench_batched(airframe, n, steps)
        print(f"batched N={n:>6}: {batched[n]:,.0f} vehicle-steps/s")
    figures = {
        "airframe": airframe.name,
        "dt_s": DT_S,
        "steps_per_s": round(single),
        "rtf_1khz": round(single * DT_S, 1),
        "batched_steps_per_s_n1": round(batched[1]),
        "batched_steps_per_s_n100": round(batched[100]),
        "batched_steps_per_s": round(batched[10_000]),
    }
    rotorpy = bench_rotorpy(airframe, commands[: args.rotorpy_steps])
    if rotorpy is None:
        print("rotorpy not installed: no side-by-side figure (pip install -e '.[bench]')")
    else:
        figures["rotorpy_steps_per_s"] = round(rotorpy)
        figures["vs_rotorpy"] = round(single / rotorpy, 1)
        print(
            f"RotorPy Multirotor, same step and inputs: {rotorpy:,.0f} steps/s "
            f"(this plant is {single / rotorpy:,.1f}x faster)"
        )
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
